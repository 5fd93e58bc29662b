"""Pixel environments with the torchrl_vg contract (uint8 ``"pixels"``, ``"success"``, task text)."""

from torchrl_vg.envs.gym_env import make_gym_env
from torchrl_vg.envs.libero import PAPER_TASKS as LIBERO_PAPER_TASKS
from torchrl_vg.envs.libero import make_libero_env, make_libero_envs, read_libero_demos
from torchrl_vg.envs.metaworld import (
    PAPER_TASKS,
    TASK_TEXTS,
    make_metaworld_env,
    make_metaworld_gym_env,
    metaworld_task_names,
    resolve_task,
    task_text,
)
from torchrl_vg.envs.kitchen import KITCHEN_TASK_TEXTS, KITCHEN_TASKS, make_kitchen_env, make_kitchen_envs
from torchrl_vg.envs.objectnav import (
    SCENES,
    ObjectNavExpert,
    ObjectNavOracle,
    make_objectnav_env,
    make_objectnav_envs,
    objectnav_task,
    objectnav_tasks,
    record_objectnav_demos,
)
from torchrl_vg.envs.pixel_env import PixelTaskEnv, PixelTaskWrapper, to_torchrl
from torchrl_vg.envs.rendering import MujocoPixelRenderer
from torchrl_vg.image_size import as_image_size

__all__ = [
    "KITCHEN_TASKS",
    "LIBERO_PAPER_TASKS",
    "make_libero_env",
    "make_libero_envs",
    "read_libero_demos",
    "KITCHEN_TASK_TEXTS",
    "SCENES",
    "ObjectNavExpert",
    "ObjectNavOracle",
    "record_objectnav_demos",
    "make_kitchen_env",
    "make_kitchen_envs",
    "make_objectnav_env",
    "make_objectnav_envs",
    "objectnav_task",
    "objectnav_tasks",
    "PAPER_TASKS",
    "TASK_TEXTS",
    "MujocoPixelRenderer",
    "PixelTaskEnv",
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
