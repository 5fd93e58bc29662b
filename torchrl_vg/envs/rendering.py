"""Fast headless MuJoCo rendering straight to uint8 channels-first images.

MuJoCo's default offscreen settings (a 4096² shadow map, 4x multisampling, reflections, a large
offscreen buffer) cost ~10x more in software rendering (llvmpipe) than the images we need. This
renderer sizes the offscreen buffer to the image, turns those off, and returns ``[3, H, W]`` uint8.

It subclasses :class:`mujoco.Renderer` (which has no hook for these settings) for two reasons:
- contexts are freed explicitly and in order: our GL context made current, the ``MjrContext`` freed
  inside it, then the GL context (``mujoco.Renderer.close`` frees the GL context first). Gymnasium's
  own viewer leaves its ``MjrContext`` to the garbage collector, which frees it later inside whatever
  context is current then, and a newer env renders black frames; envs built here never create that
  viewer and free their renderer on ``close()``.
- renderers still alive at interpreter exit are closed by an ``atexit`` hook, before EGL is torn
  down (otherwise ``__del__`` raises EGL errors at exit).
"""

from __future__ import annotations

import atexit
import copy
import os
import weakref
from collections.abc import Mapping, Sequence
from typing import Union

import mujoco
import numpy as np

from torchrl_vg.envs.mesh_simplification import simplify_meshes
from torchrl_vg.headless import setup_headless
from torchrl_vg.image_size import as_image_size  # noqa: F401  (also importable from here)

CameraLike = Union[str, int, Mapping, None]

GL_INSTALL_HINT = (
    "install a headless GL backend: `apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri` "
    "(MUJOCO_GL=egl) or `apt-get install -y libosmesa6` and set MUJOCO_GL=osmesa before importing "
    "mujoco"
)


_LIVE_RENDERERS: weakref.WeakSet = weakref.WeakSet()
_EXIT_HOOK_REGISTERED = False


def _close_live_renderers() -> None:
    for renderer in list(_LIVE_RENDERERS):
        renderer.close()


def _track(renderer: "MujocoPixelRenderer") -> None:
    # Registered after the first GL context exists: MuJoCo's EGL module registers its own
    # eglTerminate hook then, and atexit runs hooks last-in first-out, so ours runs before it.
    global _EXIT_HOOK_REGISTERED
    if not _EXIT_HOOK_REGISTERED:
        atexit.register(_close_live_renderers)
        _EXIT_HOOK_REGISTERED = True
    _LIVE_RENDERERS.add(renderer)


def _free_camera(model: mujoco.MjModel, config: Mapping) -> mujoco.MjvCamera:
    cam = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(model, cam)
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    for key, value in config.items():
        if key not in ("distance", "azimuth", "elevation", "lookat"):
            raise ValueError(
                f"free camera key {key!r} is unknown: use distance, azimuth, elevation and lookat"
            )
        if key == "lookat":
            cam.lookat[:] = np.asarray(value, dtype=np.float64)
        else:
            setattr(cam, key, float(value))
    return cam


def _resolve_camera(model: mujoco.MjModel, camera: CameraLike) -> int | mujoco.MjvCamera:
    if camera is None:
        return -1
    if isinstance(camera, Mapping):
        return _free_camera(model, camera)
    names = [model.camera(i).name for i in range(model.ncam)]
    if isinstance(camera, str):
        if camera not in names:
            raise ValueError(f"camera={camera!r} is not in this model; its cameras are {names}")
        return names.index(camera)
    if isinstance(camera, (int, np.integer)) and -1 <= int(camera) < model.ncam:
        return int(camera)
    raise ValueError(
        f"camera={camera!r} is not valid: pass one of {names}, an id in [-1, {model.ncam}), None "
        "(free camera) or a dict with distance/azimuth/elevation/lookat"
    )


def downscale_textures(model: mujoco.MjModel, max_size: int, *, copy_model: bool = True) -> mujoco.MjModel:
    """``model`` (a copy, unless ``copy_model=False``) with every texture at most ``max_size`` pixels a side: each
    face shrunk by a whole factor per axis, a block's mean per pixel (a cube's six stacked faces one by one). For the GL context
    of a small camera: LIBERO's scenes carry five 4096x4096 textures, and each context keeps an RGBA copy of every
    texture and its mipmaps (about 0.6 GB per renderer); at 64-128 px a frame samples a mipmap level far below 1024.

    Written here: MuJoCo loads textures at their files' size and has no option to cap it.

    Examples:
        >>> import mujoco
        >>> model = mujoco.MjModel.from_xml_string(
        ...     "<mujoco><asset><texture name='c' type='2d' builtin='checker' width='64' height='64'/></asset></mujoco>")
        >>> small = downscale_textures(model, 16)
        >>> int(small.tex_width[0]), int(small.tex_height[0]), int(model.tex_width[0])
        (16, 16, 64)
    """
    import cv2  # (opencv-python: a dependency; imported when a texture is capped)

    check_texture_size(max_size)
    out = copy.copy(model) if copy_model else model
    for i in range(model.ntex):
        width, height, channels, adr = (int(a[i]) for a in (model.tex_width, model.tex_height, model.tex_nchannel, model.tex_adr))
        faces = 6 if model.tex_type[i] != mujoco.mjtTexture.mjTEXTURE_2D and height == 6 * width else 1
        face_height = height // faces
        fx, fy = -(-width // max_size), -(-face_height // max_size)  # a whole factor per axis (>= 1 pixel a side)
        if fx == 1 and fy == 1:
            continue
        new_w, new_h = width // fx, face_height // fy
        image = model.tex_data[adr:adr + width * height * channels].reshape(faces, face_height, width, channels)
        # OpenCV's area resize at a whole factor is the block mean (rounded): 0.05 s for a 4096x4096 texture, against
        # 0.4 s for torch's pooling and 0.8 s for numpy's strided sum
        small = np.stack([cv2.resize(face[:new_h * fy, :new_w * fx], (new_w, new_h), interpolation=cv2.INTER_AREA).reshape(new_h, new_w, channels)
                          for face in image])
        out.tex_data[adr:adr + small.size] = small.reshape(-1)
        out.tex_width[i], out.tex_height[i] = new_w, new_h * faces
    return out


def check_texture_size(max_size) -> None:
    """A one-line ``ValueError`` unless ``max_size`` is ``None`` or an int >= 1 (a texture cap, pixels a side).

    Examples:
        >>> check_texture_size(1024)
        >>> check_texture_size(True)
        Traceback (most recent call last):
        ...
        ValueError: max_texture_size=True must be an int >= 1 (pixels a side), or None to keep the textures' size
    """
    if max_size is not None and (isinstance(max_size, bool) or not isinstance(max_size, (int, np.integer)) or max_size < 1):
        raise ValueError(f"max_texture_size={max_size!r} must be an int >= 1 (pixels a side), or None to keep the textures' size")


class MujocoPixelRenderer(mujoco.Renderer):
    """Renders a MuJoCo model's camera to uint8 ``[3, H, W]`` images, fast and headless.

    Args:
        model: the ``MjModel``; its offscreen buffer size and quality settings are changed when
            ``fast`` is set (this affects render contexts created afterwards).
        image_size: ``H`` (square) or ``(H, W)``.

    Keyword Args:
        camera: a camera name or id of the model, ``None`` for MuJoCo's default free camera, or a
            dict ``{distance, azimuth, elevation, lookat}`` for a free camera.
        rotate180: rotate frames by 180 degrees (Meta-World's cameras are mounted upside down).
        fast: offscreen buffer = image size, no multisampling, no shadows, no reflections.
        hidden_geom_groups: geom groups not drawn (MuJoCo draws groups 0-2 by default). Models
            whose collision geoms sit in a drawn group need it: robosuite/LIBERO keep collision
            geoms in group 0 and hide it in their own renderer, so ``make_libero_env`` passes ``(0,)``.
        max_mesh_faces: draw every untextured mesh with at most this many triangles (see
            :func:`~torchrl_vg.envs.mesh_simplification.simplify_meshes`); ``None`` draws the meshes
            as they are. Only the uploaded copy is simplified: physics and the live model are not.
            Software GL spends much of a frame on triangles: 2000 renders the kitchen faster with
            frames within ~1 grey level on average (``bench/other_envs_throughput.py``).
        max_texture_size: upload every texture at most this many pixels a side (see :func:`downscale_textures`);
            ``None`` uploads them as they are. Like ``max_mesh_faces``, only the uploaded copy changes.

    Raises:
        RuntimeError: no GL backend works; the message names the apt packages to install.

    Examples:
        >>> import mujoco
        >>> model = mujoco.MjModel.from_xml_string(
        ...     "<mujoco><worldbody><light pos='0 0 3'/><geom type='sphere' size='.1'/>"
        ...     "</worldbody></mujoco>")
        >>> data = mujoco.MjData(model)
        >>> renderer = MujocoPixelRenderer(model, 32)
        >>> renderer.render_pixels(data).shape, renderer.render_pixels(data).dtype
        ((3, 32, 32), dtype('uint8'))
        >>> renderer.close()
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        image_size: int | Sequence[int],
        *,
        camera: CameraLike = None,
        rotate180: bool = False,
        fast: bool = True,
        hidden_geom_groups: Sequence[int] = (),
        max_mesh_faces: int | None = None,
        max_texture_size: int | None = None,
    ) -> None:
        height, width = as_image_size(image_size)
        setup_headless()  # MUJOCO_GL=egl unless chosen, and triton loaded before the GL context
        for group in hidden_geom_groups:
            if not (isinstance(group, (int, np.integer)) and 0 <= int(group) < mujoco.mjNGROUP):
                raise ValueError(
                    f"hidden_geom_groups contains {group!r}: geom groups are ints in [0, {mujoco.mjNGROUP})"
                )
        self._camera = _resolve_camera(model, camera)
        self._rotate180 = rotate180
        if fast:
            model.vis.global_.offwidth = width
            model.vis.global_.offheight = height
            model.vis.quality.shadowsize = 0
            model.vis.quality.offsamples = 0
        else:
            model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
            model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        # The GL context uploads the meshes of the model it is built from; the scene keeps coming from
        # the live model (``self._model`` is what ``update_scene`` reads), so simplified meshes change
        # the pixels only.
        render_model = model if max_mesh_faces is None else simplify_meshes(model, max_mesh_faces)
        if max_texture_size is not None:  # the textures too (on the copy above when there is one: one copy, freed below)
            render_model = downscale_textures(render_model, max_texture_size, copy_model=render_model is model)
        self._gl_context = None
        self._mjr_context = None
        try:
            super().__init__(render_model, height, width)
        except Exception as err:  # noqa: BLE001 - any GL failure gets the same actionable message
            backend = os.environ.get("MUJOCO_GL", "<unset>")
            raise RuntimeError(
                f"No OpenGL backend works for headless rendering (MUJOCO_GL={backend}: "
                f"{type(err).__name__}: {str(err).strip().splitlines()[0] if str(err).strip() else ''}); "
                f"{GL_INSTALL_HINT}"
            ) from err
        self._model = model
        if fast:
            self.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            self.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        for group in hidden_geom_groups:
            self._scene_option.geomgroup[int(group)] = 0
        self._out = np.empty((height, width, 3), dtype=np.uint8)
        _track(self)

    def render_pixels(self, data: mujoco.MjData) -> np.ndarray:
        """Renders ``data`` from the configured camera as a contiguous uint8 ``[3, H, W]`` array."""
        self.update_scene(data, self._camera)
        img = self.render(out=self._out)
        if self._rotate180:
            img = img[::-1, ::-1]
        return np.ascontiguousarray(img.transpose(2, 0, 1))

    def close(self) -> None:
        """Frees the ``MjrContext`` inside its own GL context, then the GL context."""
        gl_context = getattr(self, "_gl_context", None)
        mjr_context = getattr(self, "_mjr_context", None)
        if mjr_context is not None:
            if gl_context is not None:
                gl_context.make_current()
            mjr_context.free()
        self._mjr_context = None
        if gl_context is not None:
            gl_context.free()
        self._gl_context = None
