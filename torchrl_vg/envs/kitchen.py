"""A Franka kitchen under the torchrl_vg env contract: one env task per kitchen subtask.

This stands in for the paper's Calvin tasks (Calvin cannot be installed from the registries here):
gymnasium-robotics' ``FrankaKitchen-v1`` has the same kinds of tasks (a light switch, sliding and
hinged cabinet doors, a microwave door, a kettle). Each env asks for one subtask; success is the
kitchen's own check (``info["step_task_completions"]``: the subtask's joints within 0.3 of their
goal), the subtask stays in the goal set once done (no removal, no termination) so hindsight
relabelling sees the whole episode, and frames come from our fast renderer through a fixed free
camera that shows every object (the model's own cameras are close-ups).
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
import torch
from torchrl.data import Bounded

from torchrl_vg.envs.gym_env import make_gym_env
from torchrl_vg.headless import setup_headless

#: the kitchen's subtasks and the text given to video models
KITCHEN_TASK_TEXTS: dict[str, str] = {
    "microwave": "open the microwave door",
    "kettle": "move the kettle to the top left burner",
    "light switch": "turn on the light switch",
    "slide cabinet": "slide the cabinet door open",
    "hinge cabinet": "open the hinged cabinet door",
    "bottom burner": "turn on the bottom burner",
    "top burner": "turn on the top burner",
}

#: the tasks of the Calvin-like benchmark (the kinds the paper's Calvin tasks have)
KITCHEN_TASKS = ("microwave", "kettle", "light switch", "slide cabinet", "hinge cabinet")

#: a free camera showing the robot and all the objects (measured: see FACTS.md)
KITCHEN_CAMERA = {"distance": 2.2, "azimuth": 70.0, "elevation": -35.0, "lookat": (-0.2, 0.5, 2.0)}


def make_kitchen_gym_env(task: str, *, max_episode_steps: int = 280) -> gym.Env:
    """The raw gymnasium ``FrankaKitchen-v1`` asking for one subtask, which stays in the goal set."""
    if task not in KITCHEN_TASK_TEXTS:
        raise ValueError(f"unknown kitchen task {task!r}; use one of {sorted(KITCHEN_TASK_TEXTS)}")
    setup_headless()
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    return gym.make(
        "FrankaKitchen-v1",
        tasks_to_complete=[task],
        remove_task_when_completed=False,
        terminate_on_tasks_completed=False,
        max_episode_steps=max_episode_steps,
        render_mode="rgb_array",
        disable_env_checker=True,
    )


def make_kitchen_env(
    task: str,
    *,
    image_size: int | Sequence[int] = 128,
    max_episode_steps: int = 280,
    camera=None,
    max_mesh_faces: int | None = 2000,
    state: bool = False,
    terminate_on_success: bool = False,
    seed: int | None = None,
    device: str | torch.device | None = None,
    sim_state: bool = False,
):
    """A kitchen subtask as a TorchRL env: uint8 ``"pixels"``, bool ``"success"``, the task text.

    Args:
        task: one of :data:`KITCHEN_TASK_TEXTS` (e.g. ``"microwave"``).

    Keyword Args:
        image_size: ``H`` or ``(H, W)``.
        max_episode_steps: the step limit (280, the kitchen's default).
        camera: a free-camera dict or a model camera name (default :data:`KITCHEN_CAMERA`).
        max_mesh_faces: triangles per drawn mesh (the Franka's visual meshes have ~130k in all);
            2000 renders faster with frames within ~1 grey level on average
            (``bench/other_envs_throughput.py``); ``None``: exact.
        state: also return the 59-D robot + object state as ``"observation"``.
        terminate_on_success: end the episode at the first success.
        seed: seeds the initial-state noise of every reset.
        sim_state: also return the simulator's exact state, ``qpos`` then ``qvel`` (float64), as ``"sim_state"``: what
            :class:`~torchrl_vg.data.KitchenOracle` plans from.

    Examples:
        >>> env = make_kitchen_env("microwave", image_size=32, seed=0)
        >>> td = env.rollout(3)
        >>> td["pixels"].shape, td["next", "success"].dtype, env.task_text, env.action_spec.shape
        (torch.Size([3, 3, 32, 32]), torch.bool, 'open the microwave door', torch.Size([9]))
        >>> env.close()
    """
    base = make_kitchen_gym_env(task, max_episode_steps=max_episode_steps)
    extra = None
    if sim_state:
        data = base.unwrapped.robot_env.data
        extra = {"sim_state": lambda: np.concatenate([data.qpos, data.qvel])}
    return make_gym_env(
        base,
        image_size=image_size,
        task_text=KITCHEN_TASK_TEXTS[task],
        task_name=task,
        success_fn=lambda info: task in info.get("step_task_completions", ()),
        camera=KITCHEN_CAMERA if camera is None else camera,
        renderer="mujoco",
        max_mesh_faces=max_mesh_faces,
        state=state,
        terminate_on_success=terminate_on_success,
        seed=seed,
        device=device,
        extra_observations=extra,
    )


def kitchen_action_spec() -> Bounded:
    """The kitchen's action spec without building an env: 9 joint velocities in [-1, 1].

    Examples:
        >>> kitchen_action_spec().shape
        torch.Size([9])
    """
    return Bounded(-1.0, 1.0, shape=(9,))


def kitchen_scene(name: str) -> str:
    """``env.task`` of the kitchen's configs: it has one scene, ``"kitchen"`` (its subtasks are ``env.tasks``).

    Examples:
        >>> kitchen_scene("kitchen")
        'kitchen'
    """
    if name != "kitchen":
        raise ValueError(f"env.task={name!r}: the kitchen has one scene, 'kitchen' (its subtasks are env.tasks)")
    return name


def make_kitchen_envs(tasks: Sequence[str] = KITCHEN_TASKS, **kwargs) -> dict:
    """Task text -> env factory for several subtasks (the multi-task collector's ``make_envs``).

    Examples:
        >>> sorted(make_kitchen_envs(("microwave", "kettle"), image_size=32))
        ['move the kettle to the top left burner', 'open the microwave door']
    """
    import functools

    unknown = [t for t in tasks if t not in KITCHEN_TASK_TEXTS]
    if unknown:
        raise ValueError(f"unknown kitchen tasks {unknown}; use any of {sorted(KITCHEN_TASK_TEXTS)}")
    return {KITCHEN_TASK_TEXTS[t]: functools.partial(make_kitchen_env, t, **kwargs) for t in tasks}
