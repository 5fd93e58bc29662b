"""Headless rendering, set up on request: nothing here runs when torchrl_vg is imported.

MuJoCo, PyOpenGL and pyglet read their backend from environment variables when they load
(``MUJOCO_GL``, ``PYOPENGL_PLATFORM``, ``PYGLET_HEADLESS``). Every env factory of torchrl_vg and
:class:`~torchrl_vg.envs.rendering.MujocoPixelRenderer` call :func:`setup_headless` before they load a
simulator or open a GL context, so that envs render without a display and without any call of yours;
a script that renders on its own (``mujoco.Renderer``, gymnasium's MuJoCo viewer, robosuite) calls it
first.
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
import os
import sys

logger = logging.getLogger(__name__)

#: MUJOCO_GL values that render without a display, and the module of MuJoCo's context for each
_HEADLESS_CONTEXTS = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa"}


def setup_headless() -> str:
    """Chooses headless rendering unless you chose a backend: ``MUJOCO_GL=egl`` (and the matching
    ``PYOPENGL_PLATFORM``), ``PYGLET_HEADLESS=true``; a variable you set is kept. Returns ``MUJOCO_GL``.

    Also loads triton's shared library (torch and tensordict load it lazily) before any GL context:
    loaded after Mesa's llvmpipe, it segfaults the process (two LLVMs in one process; measured here).
    If MuJoCo was imported before ``MUJOCO_GL`` was set, its choice of GL context is made again, so
    that renderers built from now on use the headless one. Calling it again does nothing more.

    Examples:
        >>> import os
        >>> setup_headless() == os.environ["MUJOCO_GL"]
        True
        >>> "PYGLET_HEADLESS" in os.environ
        True
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    backend = os.environ["MUJOCO_GL"].lower()
    if backend in _HEADLESS_CONTEXTS:
        os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    os.environ.setdefault("PYGLET_HEADLESS", "true")
    if "triton" not in sys.modules and importlib.util.find_spec("triton") is not None:
        importlib.import_module("triton")
    _reselect_mujoco_context(backend)
    _drop_pyopengl_import_frames()
    return os.environ["MUJOCO_GL"]


def _drop_pyopengl_import_frames() -> None:
    """PyOpenGL 4 keeps the ImportError of its optional accelerator (``OpenGL._dispatch._IMPORT_ERROR``), and its
    traceback's frames link back to every caller's frame of the moment PyOpenGL was first imported: imported while
    envs are built (the reload above), it kept their locals, those envs included, alive for the process's life (a
    LIBERO env holds over a gigabyte). The error's message stays; its frames go."""
    error = getattr(sys.modules.get("OpenGL._dispatch"), "_IMPORT_ERROR", None)
    while isinstance(error, BaseException):  # and the errors it was raised from
        error.__traceback__ = None
        error = error.__cause__ or error.__context__


def _reselect_mujoco_context(backend: str) -> None:
    """Re-runs ``mujoco.gl_context``'s backend choice if mujoco was imported with another ``MUJOCO_GL``.

    ``mujoco.Renderer`` reads ``mujoco.gl_context.GLContext`` when it is built, and that module picks
    the class once, from ``MUJOCO_GL`` at mujoco's import; reloading the module lets it pick again.
    """
    gl_context = sys.modules.get("mujoco.gl_context")
    wanted = _HEADLESS_CONTEXTS.get(backend)
    if gl_context is None or wanted is None:
        return
    chosen = getattr(gl_context, "GLContext", None)
    if chosen is None or getattr(chosen, "__module__", "") != wanted:
        logger.info("mujoco was imported before MUJOCO_GL=%s was set: choosing its %s context now", backend, backend)
        importlib.reload(gl_context)
