"""Meta-World tasks as TorchRL pixel environments (the paper's main benchmark).

Frames are rendered by :class:`~torchrl_vg.envs.rendering.MujocoPixelRenderer` directly at the
image size, upright (Meta-World's cameras are mounted upside down), with fresh object layouts at
every reset drawn from the env's own seeded generator.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Literal

import gymnasium as gym
import numpy as np
import torch

from torchrl_vg import keys
from torchrl_vg.envs.pixel_env import PixelTaskWrapper, to_torchrl
from torchrl_vg.envs.rendering import MujocoPixelRenderer
from torchrl_vg.headless import setup_headless
from torchrl_vg.image_size import as_image_size

#: Natural-language descriptions of the Meta-World v3 tasks, given to video models.
TASK_TEXTS: dict[str, str] = {
    "assembly-v3": "put the ring on the peg",
    "basketball-v3": "dunk the basketball into the basket",
    "bin-picking-v3": "move the cube from one bin to the other",
    "box-close-v3": "put the lid on the box",
    "button-press-topdown-v3": "press the button from the top",
    "button-press-topdown-wall-v3": "press the button from the top behind the wall",
    "button-press-v3": "press the button",
    "button-press-wall-v3": "press the button behind the wall",
    "coffee-button-v3": "press the button of the coffee machine",
    "coffee-pull-v3": "pull the mug from the coffee machine",
    "coffee-push-v3": "push the mug under the coffee machine",
    "dial-turn-v3": "turn the dial",
    "disassemble-v3": "pick the ring off the peg",
    "door-close-v3": "close the door",
    "door-lock-v3": "lock the door by turning the lock",
    "door-open-v3": "open the door",
    "door-unlock-v3": "unlock the door by turning the lock",
    "hand-insert-v3": "insert the gripper into the hole",
    "drawer-close-v3": "close the drawer",
    "drawer-open-v3": "open the drawer",
    "faucet-open-v3": "turn the faucet on",
    "faucet-close-v3": "turn the faucet off",
    "hammer-v3": "hammer the nail into the wall",
    "handle-press-side-v3": "press the handle down from the side",
    "handle-press-v3": "press the handle down",
    "handle-pull-side-v3": "pull the handle up from the side",
    "handle-pull-v3": "pull the handle up",
    "lever-pull-v3": "pull the lever up",
    "pick-place-wall-v3": "pick up the puck and place it at the goal behind the wall",
    "pick-out-of-hole-v3": "pick the peg out of the hole",
    "pick-place-v3": "pick up the puck and place it at the goal",
    "plate-slide-v3": "slide the plate into the cabinet",
    "plate-slide-side-v3": "slide the plate into the cabinet from the side",
    "plate-slide-back-v3": "slide the plate out of the cabinet",
    "plate-slide-back-side-v3": "slide the plate out of the cabinet to the side",
    "peg-insert-side-v3": "insert the peg into the hole from the side",
    "peg-unplug-side-v3": "unplug the peg sideways",
    "soccer-v3": "kick the ball into the goal",
    "stick-push-v3": "grasp the stick and push the box with it",
    "stick-pull-v3": "grasp the stick and pull the box with it",
    "push-v3": "push the puck to the goal",
    "push-wall-v3": "push the puck to the goal behind the wall",
    "push-back-v3": "push the puck back to the goal",
    "reach-v3": "reach the goal position",
    "reach-wall-v3": "reach the goal position behind the wall",
    "shelf-place-v3": "pick up the puck and place it on the shelf",
    "sweep-into-v3": "sweep the puck into the hole",
    "sweep-v3": "sweep the puck off the table",
    "window-open-v3": "push the window open",
    "window-close-v3": "push the window closed",
}

#: The six Meta-World tasks of the paper's results table.
PAPER_TASKS: tuple[str, ...] = (
    "door-open-v3",
    "door-close-v3",
    "handle-press-v3",
    "hammer-v3",
    "assembly-v3",
    "faucet-open-v3",
)

#: Meta-World's own step limit; the paper uses 120-step episodes.
_METAWORLD_MAX_PATH_LENGTH = 500

StateMode = Literal["proprio", "full"]


def metaworld_task_names() -> list[str]:
    """All Meta-World v3 task names, e.g. ``"door-open-v3"``.

    Examples:
        >>> len(metaworld_task_names()), "door-open-v3" in metaworld_task_names()
        (50, True)
    """
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    return list(ALL_V3_ENVIRONMENTS)


def resolve_task(task: str) -> str:
    """Canonical v3 task name: ``"door-open"`` and ``"door-open-v3"`` both give ``"door-open-v3"``.

    Raises:
        ValueError: the task is unknown; the message lists the valid names.

    Examples:
        >>> resolve_task("door-open")
        'door-open-v3'
    """
    names = metaworld_task_names()
    name = (task if task.endswith("-v3") else f"{task}-v3") if isinstance(task, str) else None
    if name not in names:
        raise ValueError(f"unknown Meta-World task {task!r}; valid tasks: {', '.join(names)}")
    return name


def task_text(task: str) -> str:
    """The natural-language description of a Meta-World task.

    Examples:
        >>> task_text("door-open-v3")
        'open the door'
    """
    return TASK_TEXTS[resolve_task(task)]


class _SeedOnReset(gym.Wrapper):
    """Meta-World's ``reset(seed=...)`` ignores the seed; this routes it to the env's ``seed()``."""

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.env.unwrapped.seed(int(seed))
        return self.env.reset(options=options)


def make_metaworld_gym_env(
    task: str,
    *,
    image_size: int | Sequence[int] = 128,
    camera: str = "corner",
    max_episode_steps: int = 120,
    seed: int | None = None,
    random_init: bool = True,
    state: StateMode | None = None,
    terminate_on_success: bool = False,
    sim_state: bool = False,
    max_mesh_faces: int | None = None,
) -> PixelTaskWrapper:
    """The gymnasium side of :func:`make_metaworld_env` (same arguments, no TorchRL wrapper).

    Examples:
        >>> env = make_metaworld_gym_env("door-open", image_size=32)
        >>> obs, info = env.reset(seed=0)
        >>> obs["pixels"].shape, env.task_text
        ((3, 32, 32), 'open the door')
        >>> env.close()
    """
    setup_headless()
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE

    name = resolve_task(task)
    hw = as_image_size(image_size)
    if not (isinstance(max_episode_steps, int) and 1 <= max_episode_steps <= _METAWORLD_MAX_PATH_LENGTH):
        raise ValueError(
            f"max_episode_steps={max_episode_steps!r} must be an int in [1, {_METAWORLD_MAX_PATH_LENGTH}]"
        )
    if state not in (None, "proprio", "full"):
        raise ValueError(f"state={state!r} must be None, 'proprio' (hand xyz + gripper) or 'full' (39-D)")
    raw = ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE[f"{name}-goal-observable"](seed=seed)
    # Fresh layout at every reset from the env's own (seeded) generator, or the construction layout.
    raw._freeze_rand_vec = not random_init
    raw.seeded_rand_vec = True
    raw.max_path_length = max_episode_steps
    renderer = MujocoPixelRenderer(raw.model, hw, camera=camera, rotate180=True, max_mesh_faces=max_mesh_faces)
    state_fn = None
    if state == "proprio":
        state_fn = _proprio
    elif state == "full":
        state_fn = _full_state
    env = PixelTaskWrapper(
        _SeedOnReset(raw),
        render_pixels=lambda: renderer.render_pixels(raw.data),
        task_name=name,
        task_text=TASK_TEXTS[name],
        state_fn=state_fn,
        terminate_on_success=terminate_on_success,
        close_fn=renderer.close,
        extra_observations={keys.SIM_STATE: functools.partial(get_sim_state, raw)} if sim_state else None,
    )
    env.camera = camera
    return env


def get_sim_state(raw_env) -> np.ndarray:
    """The simulator state that :func:`set_sim_state` restores: the object layout (Meta-World's
    ``rand_vec``), joint positions and velocities, and the mocap pose that drives the hand."""
    data = raw_env.unwrapped.data
    return np.concatenate(
        [np.asarray(raw_env.unwrapped._last_rand_vec, dtype=np.float64), data.qpos, data.qvel, data.mocap_pos.ravel(), data.mocap_quat.ravel()]
    )


def set_sim_state(raw_env, state: np.ndarray) -> np.ndarray:
    """Puts a Meta-World env (the raw one) in the state of :func:`get_sim_state`; returns its observation."""
    env = raw_env.unwrapped
    model, data = env.model, env.data
    n_rand = np.asarray(env._last_rand_vec).size
    sizes = [n_rand, model.nq, model.nv, data.mocap_pos.size, data.mocap_quat.size]
    if state.size != sum(sizes):
        raise ValueError(f"a sim state of {state.size} values does not fit {env.task_name} (expected {sum(sizes)})")
    rand_vec, qpos, qvel, mocap_pos, mocap_quat = np.split(np.asarray(state, dtype=np.float64), np.cumsum(sizes)[:-1])
    frozen = env._freeze_rand_vec
    env._last_rand_vec, env._freeze_rand_vec = rand_vec, True
    env.reset()
    env._freeze_rand_vec = frozen
    data.mocap_pos[:] = mocap_pos.reshape(data.mocap_pos.shape)
    data.mocap_quat[:] = mocap_quat.reshape(data.mocap_quat.shape)
    env.set_state(qpos, qvel)
    env._prev_obs = env._get_curr_obs_combined_no_goal()
    return env._get_obs()


def _proprio(obs: np.ndarray) -> np.ndarray:
    return obs[:4]


def _full_state(obs: np.ndarray) -> np.ndarray:
    return obs


def make_metaworld_env(
    task: str,
    *,
    image_size: int | Sequence[int] = 128,
    camera: str = "corner",
    max_episode_steps: int = 120,
    seed: int | None = None,
    random_init: bool = True,
    state: StateMode | None = None,
    terminate_on_success: bool = False,
    sim_state: bool = False,
    max_mesh_faces: int | None = None,
    device: str | torch.device | None = None,
):
    """A Meta-World task as a TorchRL env with uint8 ``"pixels"`` and a ``"success"`` flag.

    Args:
        task: a Meta-World v3 task, with or without the ``-v3`` suffix (``"door-open"``).

    Keyword Args:
        image_size: ``H`` (square) or ``(H, W)``; frames are rendered at this size directly.
        camera: one of the model's cameras (``corner``, ``corner2``, ``corner3``, ``topview``, ...).
        max_episode_steps: the step limit (``truncated``); the paper uses 120.
        seed: seeds the layouts: the same seed gives the same sequence of layouts.
        random_init: a fresh object layout at every reset (``True``) or one fixed layout.
        state: also return the state under ``"observation"``: ``"proprio"`` (hand xyz and gripper,
            4-D) or ``"full"`` (Meta-World's 39-D vector, which includes the goal position).
        sim_state: also return ``"sim_state"`` (float64: layout, qpos, qvel, mocap), which lets
            :class:`~torchrl_vg.video.OracleVideoModel` replay the scripted expert from here.
        terminate_on_success: set ``terminated`` at the first success (evaluation); exploration
            keeps going until the step limit.
        max_mesh_faces: draw each mesh with at most this many triangles (2000: faster, with
            frames within ~0.4 grey levels on average; ``bench/env_throughput.py``);
            ``None`` (default) renders the exact frames that video models trained on Meta-World
            (AVDC's) saw.
        device: the TorchRL env's device; None (the default) keeps its tensors on the CPU without
            the per-step ``.to(device)`` copy that an explicit ``"cpu"`` makes TorchRL do.

    Returns:
        a :class:`~torchrl_vg.envs.PixelTaskEnv`; ``env.task_name`` and ``env.task_text`` describe the task.

    Examples:
        >>> env = make_metaworld_env("door-open-v3", image_size=64, seed=0)
        >>> td = env.rollout(5)
        >>> td["pixels"].shape, td["pixels"].dtype, td["next", "success"].dtype
        (torch.Size([5, 3, 64, 64]), torch.uint8, torch.bool)
        >>> env.task_text
        'open the door'
        >>> env.close()
    """
    gym_env = make_metaworld_gym_env(
        task,
        image_size=image_size,
        camera=camera,
        max_episode_steps=max_episode_steps,
        seed=seed,
        random_init=random_init,
        state=state,
        terminate_on_success=terminate_on_success,
        sim_state=sim_state,
        max_mesh_faces=max_mesh_faces,
    )
    return to_torchrl(gym_env, device=device, seed=seed)
