"""Any gymnasium env that renders rgb arrays, under the torchrl_vg env contract.

This is how users bring their own envs: give the task text, and say how success is reported if it
is not ``info["success"]`` / ``info["is_success"]``. MuJoCo-based envs are rendered by our fast
renderer (offscreen buffer at the image size, no shadows/reflections/multisampling); others through
their own ``render()``, resized when needed.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F

from torchrl_vg.envs.pixel_env import PixelTaskWrapper, SuccessFn, to_torchrl
from torchrl_vg.envs.rendering import CameraLike, MujocoPixelRenderer
from torchrl_vg.headless import setup_headless
from torchrl_vg.image_size import as_image_size

logger = logging.getLogger(__name__)

_FREE_CAMERA_KEYS = ("distance", "azimuth", "elevation", "lookat")


def _mujoco_parts(env: gym.Env):
    """``(model, data)`` of a MuJoCo-based env, or ``None``."""
    import mujoco

    unwrapped = env.unwrapped
    model, data = getattr(unwrapped, "model", None), getattr(unwrapped, "data", None)
    if isinstance(model, mujoco.MjModel) and isinstance(data, mujoco.MjData):
        return model, data
    return None


def _default_camera(env: gym.Env) -> CameraLike:
    """The env's own default view (gymnasium MuJoCo envs keep it on their renderer), if any."""
    unwrapped = env.unwrapped
    renderer = getattr(unwrapped, "mujoco_renderer", None)
    camera_name = getattr(renderer, "camera_name", None)
    if camera_name is not None:
        return camera_name
    camera_id = getattr(renderer, "camera_id", None)
    if camera_id is not None and camera_id != -1:
        return int(camera_id)
    config = getattr(renderer, "default_cam_config", None)
    if isinstance(config, Mapping):
        return {k: v for k, v in config.items() if k in _FREE_CAMERA_KEYS}
    return None


class _ResizedRender:
    """Frames from ``env.render()`` (HWC uint8), resized with antialiasing when not at ``hw``."""

    def __init__(self, env: gym.Env, hw: tuple[int, int]) -> None:
        self.env, self.hw, self._warned = env, hw, False

    def __call__(self) -> np.ndarray:
        frame = self.env.render()
        if not (isinstance(frame, np.ndarray) and frame.ndim == 3 and frame.shape[-1] == 3):
            raise ValueError(
                f"env.render() returned {type(frame).__name__} {getattr(frame, 'shape', '')}; "
                "create the env with render_mode='rgb_array'"
            )
        if frame.dtype != np.uint8:  # a float frame in [0, 1] would turn black when cast
            raise ValueError(f"env.render() returned {frame.dtype} frames; render uint8 RGB in [0, 255] (e.g. (frame * 255).astype(np.uint8))")
        chw = torch.from_numpy(np.ascontiguousarray(frame)).permute(2, 0, 1)
        if tuple(chw.shape[1:]) != self.hw:
            if not self._warned:
                logger.info("resizing rendered frames from %s to %s", tuple(chw.shape[1:]), self.hw)
                self._warned = True
            resized = F.interpolate(chw[None].float(), size=self.hw, mode="bilinear", antialias=True)
            chw = resized[0].round().clamp(0, 255).to(torch.uint8)
        return chw.contiguous().numpy()


def make_gym_env(
    env_or_id: str | gym.Env,
    *,
    image_size: int | Sequence[int],
    task_text: str,
    task_name: str | None = None,
    success_fn: SuccessFn | None = None,
    camera: CameraLike = None,
    rotate180: bool = False,
    renderer: Literal["auto", "mujoco", "env"] = "auto",
    max_mesh_faces: int | None = None,
    max_episode_steps: int | None = None,
    state: bool = False,
    terminate_on_success: bool = False,
    seed: int | None = None,
    device: str | torch.device | None = None,
    make_kwargs: Mapping[str, Any] | None = None,
    extra_observations: Mapping[str, Any] | None = None,
):
    """Wraps a gymnasium env (or id) as a TorchRL env with the torchrl_vg contract.

    Args:
        env_or_id: a gymnasium env created with ``render_mode="rgb_array"``, or a registered id
            (created here with ``render_mode="rgb_array"`` and ``make_kwargs``).

    Keyword Args:
        image_size: ``H`` (square) or ``(H, W)`` of ``"pixels"``.
        task_text: the task description given to video models.
        task_name: a short task identifier (defaults to the env id).
        success_fn: ``info -> bool-like``; by default ``info["success"]`` or ``info["is_success"]``.
        camera: for MuJoCo envs: a camera name/id, a free-camera dict
            ``{distance, azimuth, elevation, lookat}``, or ``None`` for the env's own default view.
        rotate180: rotate frames by 180 degrees (for cameras mounted upside down).
        renderer: ``"auto"`` uses the fast MuJoCo renderer when the env is MuJoCo-based, else
            ``env.render()``; ``"mujoco"``/``"env"`` force one.
        max_mesh_faces: for the MuJoCo renderer: draw meshes with at most this many triangles
            each (``None``: as they are); see :class:`~torchrl_vg.envs.rendering.MujocoPixelRenderer`.
        max_episode_steps: the step limit (``truncated`` after that many steps), as in
            :func:`~torchrl_vg.envs.make_metaworld_env`: given to ``gymnasium.make`` for an id, a
            gymnasium ``TimeLimit`` around an env instance; ``None`` keeps the env's own limit.
        state: also return the env's observation, flattened to float32, under ``"observation"``.
        terminate_on_success: set ``terminated`` at the first success.
        seed: seeds the env (``env.set_seed``).
        device: the TorchRL env's device; None (the default) keeps its tensors on the CPU without
            the per-step ``.to(device)`` copy that an explicit ``"cpu"`` makes TorchRL do.
        make_kwargs: extra keyword arguments of ``gymnasium.make`` when an id is given.
        extra_observations: more observation entries, name -> a callable returning a 1-D array after each reset and
            step (e.g. the kitchen's ``"sim_state"`` for its oracle; see :class:`PixelTaskWrapper`).

    Examples:
        >>> import gymnasium_robotics, gymnasium as gym
        >>> gym.register_envs(gymnasium_robotics)
        >>> env = make_gym_env("FetchReach-v4", image_size=64, task_text="reach the red dot", max_episode_steps=3, seed=0)
        >>> td = env.rollout(10)
        >>> td["pixels"].shape, td["next", "success"].shape, td["next", "truncated"][-1].item()
        (torch.Size([3, 3, 64, 64]), torch.Size([3, 1]), True)
        >>> env.close()
    """
    hw = as_image_size(image_size)
    setup_headless()  # before gymnasium makes a MuJoCo env (and its own renderer reads MUJOCO_GL)
    if renderer not in ("auto", "mujoco", "env"):
        raise ValueError(f"renderer={renderer!r} must be 'auto', 'mujoco' or 'env'")
    gym_env, name = _gym_env(env_or_id, task_name, max_episode_steps, make_kwargs)
    render_pixels, close_fn = _pixel_source(
        gym_env, name, hw, camera=camera, rotate180=rotate180, renderer=renderer, max_mesh_faces=max_mesh_faces
    )
    state_fn = None
    if state:
        space = gym_env.observation_space
        state_fn = lambda obs: gym.spaces.flatten(space, obs)  # noqa: E731
    wrapped = PixelTaskWrapper(
        gym_env,
        render_pixels=render_pixels,
        task_name=name,
        task_text=task_text,
        state_fn=state_fn,
        success_fn=success_fn,
        terminate_on_success=terminate_on_success,
        close_fn=close_fn,
        extra_observations=extra_observations,
    )
    return to_torchrl(wrapped, device=device, seed=seed)


def _gym_env(
    env_or_id: str | gym.Env, task_name: str | None, max_episode_steps: int | None, make_kwargs: Mapping[str, Any] | None
) -> tuple[gym.Env, str]:
    """The gymnasium env of :func:`make_gym_env` (made from an id, or the instance) and its task name."""
    if max_episode_steps is not None and not (
        isinstance(max_episode_steps, (int, np.integer)) and not isinstance(max_episode_steps, bool) and max_episode_steps >= 1
    ):
        raise ValueError(f"max_episode_steps={max_episode_steps!r} must be a positive int, or None for the env's own limit")
    if isinstance(env_or_id, str):
        kwargs = dict(make_kwargs or {})
        if max_episode_steps is not None:
            if "max_episode_steps" in kwargs:
                raise ValueError(
                    f"max_episode_steps={max_episode_steps!r} and make_kwargs['max_episode_steps']="
                    f"{kwargs['max_episode_steps']!r} both set the step limit: pass only max_episode_steps"
                )
            kwargs["max_episode_steps"] = int(max_episode_steps)
        try:
            gym_env = gym.make(env_or_id, render_mode="rgb_array", **kwargs)
        except gym.error.Error as err:
            raise ValueError(
                f"gymnasium cannot make {env_or_id!r} ({err}); register it first (e.g. "
                "gym.register_envs(gymnasium_robotics)) or pass an env instance"
            ) from err
        return gym_env, task_name or env_or_id
    if isinstance(env_or_id, gym.Env):
        if make_kwargs:
            raise ValueError("make_kwargs is only used with an env id, not with an env instance")
        name = task_name or (env_or_id.spec.id if env_or_id.spec is not None else type(env_or_id.unwrapped).__name__)
        if max_episode_steps is not None:
            return gym.wrappers.TimeLimit(env_or_id, max_episode_steps=int(max_episode_steps)), name
        return env_or_id, name
    raise TypeError(f"env_or_id must be a gymnasium env or an env id, got {type(env_or_id).__name__}")


def _pixel_source(
    gym_env: gym.Env,
    name: str,
    hw: tuple[int, int],
    *,
    camera: CameraLike,
    rotate180: bool,
    renderer: str,
    max_mesh_faces: int | None,
) -> tuple[Callable[[], np.ndarray], Callable[[], None] | None]:
    """``(render_pixels, close_fn)`` of :func:`make_gym_env`: the fast MuJoCo renderer, or the env's own ``render()``."""
    parts = _mujoco_parts(gym_env)
    if renderer == "mujoco" and parts is None:
        raise ValueError(f"renderer='mujoco' needs a MuJoCo-based env; {name!r} has no MjModel/MjData")
    if parts is not None and renderer in ("auto", "mujoco"):
        model, data = parts
        fast = MujocoPixelRenderer(
            model,
            hw,
            camera=camera if camera is not None else _default_camera(gym_env),
            rotate180=rotate180,
            max_mesh_faces=max_mesh_faces,
        )
        return (lambda: fast.render_pixels(data)), fast.close
    if camera is not None:
        raise ValueError("camera is only used by the MuJoCo renderer; configure the env's own camera")
    if max_mesh_faces is not None:
        raise ValueError(
            f"max_mesh_faces={max_mesh_faces!r} is only used by the MuJoCo renderer; pass None with renderer='env'"
        )
    if gym_env.render_mode != "rgb_array":
        raise ValueError(
            f"env {name!r} has render_mode={gym_env.render_mode!r}; create it with render_mode='rgb_array'"
        )
    render_pixels = _ResizedRender(gym_env, hw)
    if rotate180:
        plain = render_pixels
        return (lambda: np.ascontiguousarray(plain()[:, ::-1, ::-1])), None
    return render_pixels, None
