"""torchrl_vg: ground video models to robot actions through goal-conditioned exploration.

TorchRL components for the method of Luo & Du (ICLR 2025): pixel environments, a hindsight
replay buffer, chunked random exploration, a goal-conditioned diffusion policy and video models.

Examples:
    >>> import torchrl_vg
    >>> torchrl_vg.__version__
    '0.1.0'
"""

from __future__ import annotations

import importlib.util
import os

# Headless rendering by default. MuJoCo reads MUJOCO_GL once, when it is first imported, so this
# has to happen before anything imports mujoco; a user's own choice is kept.
os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"].lower() in ("egl", "osmesa"):
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"].lower())

# Loading triton's shared library (torch and tensordict import it lazily) after Mesa's llvmpipe was
# loaded by a GL context segfaults the process (two LLVMs in one process; measured here), so it is
# loaded first. A script that renders before importing torchrl_vg has to import torch's stack first.
if importlib.util.find_spec("triton") is not None:
    import triton  # noqa: F401

__version__ = "0.1.0"
