"""Pixel environments with the torchrl_vg contract (uint8 ``"pixels"``, ``"success"``, task text)."""

from torchrl_vg.envs.gym_env import make_gym_env
from torchrl_vg.envs.metaworld import (
    PAPER_TASKS,
    TASK_TEXTS,
    make_metaworld_env,
    make_metaworld_gym_env,
    metaworld_task_names,
    resolve_task,
    task_text,
)
from torchrl_vg.envs.pixel_env import PixelTaskWrapper, to_torchrl
from torchrl_vg.envs.rendering import MujocoPixelRenderer, as_image_size

__all__ = [
    "PAPER_TASKS",
    "TASK_TEXTS",
    "MujocoPixelRenderer",
    "PixelTaskWrapper",
    "as_image_size",
    "make_gym_env",
    "make_metaworld_env",
    "make_metaworld_gym_env",
    "metaworld_task_names",
    "resolve_task",
    "task_text",
    "to_torchrl",
]
