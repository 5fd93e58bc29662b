"""The env families a sweep runs every method on (``examples/compare.py env=...``): Meta-World, the kitchen, LIBERO and
object navigation.

A :class:`Benchmark` is what a comparison needs of an env family, in one place: one task's env (the oracle's sim
state when asked), expert demos with actions (the baselines' data), the oracle, the config of our method's example
and the words that run it on one task, its envs per episode kind and its action spec::

    compare.py env=kitchen tasks=[slide cabinet]  ->  BENCHMARKS["kitchen"]  ->  make_env / record_demos / oracle
                                                                              ->  ours: run_or_reuse(config, words, **ours_kwargs)

LIBERO's demos and oracle are its scripted expert's (:mod:`torchrl_vg.data.libero_expert`); ours runs through
``examples/libero_scene.py``'s config on the one task. Object navigation's ours is one multi-task run per scene
(``examples/objectnav.py``'s, :func:`~torchrl_vg.experiment.make_objectnav_experiment`), read per target; its actions
are discrete, so only the single-action baselines (bc, gcbc, mt_bc) run on it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from torchrl.envs import EnvBase

from torchrl_vg.data import record_expert_episodes
from torchrl_vg.data.kitchen_expert import record_kitchen_demos
from torchrl_vg.data.libero_expert import record_libero_demos
from torchrl_vg.envs import make_metaworld_env
from torchrl_vg.envs.kitchen import KITCHEN_TASK_TEXTS, kitchen_action_spec, kitchen_scene, make_kitchen_env, make_kitchen_envs
from torchrl_vg.envs.libero import (PAPER_TASKS, PAPER_TASKS_BY_TEXT, SCENES, libero_action_spec, make_libero_env, make_libero_envs,
                                    resolve_scene, scene_tasks)
from torchrl_vg.envs.metaworld import resolve_task
from torchrl_vg.envs.objectnav import (make_objectnav_env, objectnav_scene, objectnav_task, objectnav_tasks,
                                       record_objectnav_demos)
from torchrl_vg.experiment.objectnav_experiment import OBJECTNAV_WORDS, make_objectnav_experiment
from torchrl_vg.experiment.video_models import oracle_video_model

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@dataclass(frozen=True)
class Benchmark:
    """An env family, as a sweep uses it.

    Attributes:
        name: its word (``env=<name>``).
        camera: its default camera (what ``env.camera=auto`` means).
        resolve_task: a task's canonical name (or a one-line ``ValueError`` naming the known ones).
        make_env: ``(task, *, image_size, camera, max_episode_steps, sim_state)`` -> a TorchRL env with uint8 pixels
            (and the sim state the oracle plans from when ``sim_state``).
        record_demos: ``(task, n, *, image_size, camera, seed, max_episode_steps, out_dir)`` -> the expert's demos with
            their actions, saved to ``out_dir``.
        oracle: ``(*, image_size, camera, max_episode_steps)`` -> its oracle video model: the family's
            :func:`~torchrl_vg.experiment.video_models.oracle_video_model`, the factory ours' ``video=oracle`` uses too
            (object navigation's plans a path of at most ``max_episode_steps``; the others' experts have their own limit).
        config: our method's example config.
        ours_words: a task -> the words that run our example on it alone.
        ours_kwargs: what :func:`~torchrl_vg.experiment.run_or_reuse` needs beyond the config for this family
            (``resolve``, ``env_factories``, ``action_spec``; none for Meta-World, the default).
        avdc: whether AVDC's action baseline (flow + the simulator's depth) runs on it.
        discrete: whether its actions are discrete (then the diffusion baselines, which predict continuous chunks, do not run).
        compare_words: the comparison config's words for it, applied before the command line's (object navigation's
            tasks, methods, episode length and plan spacing in place of Meta-World's); they come after the preset's keys.
        shared: the comparison config's keys handed to ours, section -> keys (``None``: env, policy and eval's of
            the manipulation families).
        ours_run: a task -> the name of ours' run that learns it (``None``: the task itself; object navigation: its
            scene, whose one run learns the three targets).

    Examples:
        >>> bench = BENCHMARKS["kitchen"]
        >>> bench.resolve_task("slide cabinet"), bench.ours_words("slide cabinet"), bench.avdc
        ('slide cabinet', ['env.tasks=["slide cabinet"]'], False)
        >>> BENCHMARKS["metaworld"].ours_words(BENCHMARKS["metaworld"].resolve_task("door-open"))
        ['task=door-open-v3']
        >>> BENCHMARKS["libero"].ours_words(BENCHMARKS["libero"].resolve_task("put the red mug on the plate"))
        ['env.task=LIVING_ROOM_SCENE6', 'env.tasks=[LIVING_ROOM_SCENE6_put_the_red_mug_on_the_plate]']
        >>> nav = BENCHMARKS["objectnav"]
        >>> task = nav.resolve_task("go to the red box")
        >>> task, nav.ours_words(task), nav.ours_run(task), nav.discrete
        ('studio/red box', ['env.scene=studio'], 'studio', True)
        >>> nav.oracle(image_size=16, camera=None, max_episode_steps=10).max_steps  # the episodes' limit, as ours' oracle
        10
    """

    name: str
    camera: Any
    resolve_task: Callable[[str], str]
    make_env: Callable[..., EnvBase]
    record_demos: Callable[..., Any]
    oracle: Callable[..., Any]
    config: Path
    ours_words: Callable[[str], list[str]]
    ours_kwargs: dict[str, Any]
    avdc: bool
    discrete: bool = False
    compare_words: tuple[str, ...] = ()
    shared: dict[str, tuple[str, ...]] | None = None
    ours_run: Callable[[str], str] | None = None


def _metaworld_env(task: str, *, image_size, camera, max_episode_steps: int, sim_state: bool) -> EnvBase:
    return make_metaworld_env(task, image_size=image_size, camera=camera, max_episode_steps=max_episode_steps, sim_state=sim_state,
                              state="full" if sim_state else None)


def _metaworld_demos(task: str, n: int, *, image_size, camera, seed: int, max_episode_steps: int, out_dir):
    return record_expert_episodes(task, n, image_size=image_size, camera=camera, seed=seed, keep_actions=True,
                                  max_episode_steps=max_episode_steps, out_dir=out_dir)


def _kitchen_task(task: str) -> str:
    if task not in KITCHEN_TASK_TEXTS:
        raise ValueError(f"task={task!r} is not a kitchen subtask; use one of {sorted(KITCHEN_TASK_TEXTS)}")
    return task


def kitchen_env_factories(cfg: dict[str, Any]):
    """The kitchen example's envs: ``env.tasks`` (its subtasks), a factory per episode kind (the oracle plans from the
    envs' exact sim state), as :func:`~torchrl_vg.experiment.components.metaworld_env_factories` gives Meta-World's.

    Examples:
        >>> make = kitchen_env_factories({"env": {"tasks": ["light switch"], "image_size": 16, "camera": None}, "video": {"model": "oracle"}})
        >>> list(make("random", 120))
        ['turn on the light switch']
    """
    env, oracle = cfg["env"], cfg["video"]["model"] == "oracle"

    def make_envs(mode: str, max_episode_steps: int) -> dict:
        return make_kitchen_envs(env["tasks"], image_size=env["image_size"], camera=env["camera"], max_episode_steps=max_episode_steps,
                                 sim_state=oracle)

    return make_envs


def _kitchen_env(task: str, *, image_size, camera, max_episode_steps: int, sim_state: bool) -> EnvBase:
    return make_kitchen_env(task, image_size=image_size, camera=camera, max_episode_steps=max_episode_steps, sim_state=sim_state)


def _kitchen_demos(task: str, n: int, *, image_size, camera, seed: int, max_episode_steps: int, out_dir):
    if camera is not None:
        raise ValueError(f"env.camera={camera!r}: the kitchen's expert demos are recorded with its own camera; give env.camera=auto")
    return record_kitchen_demos(task, n, image_size=image_size, seed=seed, keep_actions=True, max_episode_steps=max_episode_steps,
                                out_dir=out_dir)


def _libero_task(task: str) -> str:
    """A paper LIBERO task's name from its name or its text."""
    if task in PAPER_TASKS or task in PAPER_TASKS_BY_TEXT:
        return PAPER_TASKS_BY_TEXT.get(task, task)
    raise ValueError(f"task={task!r} is not one of the paper's LIBERO tasks; use a name or text of {sorted(PAPER_TASKS_BY_TEXT)}")


def _libero_scene_of(task: str) -> str:
    return next(scene for scene, tasks in SCENES.items() if task in tasks)


def libero_env_factories(cfg: dict[str, Any]):
    """The LIBERO example's envs: the scene's tasks (``env.task``, ``env.tasks``), a factory per episode kind; the
    video-guided ones give the grasp primitive its depth (``explore.grasp_primitive``) and every env its exact sim state
    when the oracle plans from it.

    Examples:
        >>> cfg = {"env": {"task": "LIVING_ROOM_SCENE6", "tasks": [2], "image_size": 16, "camera": "agentview"},
        ...        "explore": {"grasp_primitive": True}, "video": {"model": "oracle"}}
        >>> list(libero_env_factories(cfg)("video", 120))  # builds nothing yet
        ['put the red mug on the plate']
    """
    env, grasp, oracle = cfg["env"], bool(cfg["explore"]["grasp_primitive"]), cfg["video"]["model"] == "oracle"
    tasks = scene_tasks(env["task"], env["tasks"])

    def make_envs(mode: str, max_episode_steps: int) -> dict:
        return make_libero_envs(tasks, image_size=env["image_size"], camera=env["camera"], max_episode_steps=max_episode_steps,
                                grasp_probe=grasp and mode == "video", sim_state=oracle)

    return make_envs


def _libero_env(task: str, *, image_size, camera, max_episode_steps: int, sim_state: bool) -> EnvBase:
    return make_libero_env(task, image_size=image_size, camera=camera, max_episode_steps=max_episode_steps, sim_state=sim_state)


def _libero_demos(task: str, n: int, *, image_size, camera, seed: int, max_episode_steps: int, out_dir):
    return record_libero_demos(task, n, image_size=image_size, camera=camera, seed=seed, keep_actions=True, max_episode_steps=max_episode_steps,
                               out_dir=out_dir)


def _objectnav_task(task: str) -> str:
    """An object-navigation task's name (``studio/red box``) from its name or its text (``go to the red box``)."""
    for scene, target in objectnav_tasks():
        if task in objectnav_task(scene, target):
            return objectnav_task(scene, target)[0]
    raise ValueError(f"task={task!r} is not an object-navigation task; use a scene/target name or its text, e.g. "
                     f"{[objectnav_task(*t)[0] for t in objectnav_tasks()][:3]}")


def _objectnav_env(task: str, *, image_size, camera, max_episode_steps: int, sim_state: bool) -> EnvBase:
    return make_objectnav_env(*task.split("/"), image_size=image_size, max_episode_steps=max_episode_steps, sim_state=sim_state)


def _objectnav_demos(task: str, n: int, *, image_size, camera, seed: int, max_episode_steps: int, out_dir):
    return record_objectnav_demos(*task.split("/"), n, image_size=image_size, seed=seed, keep_actions=True, max_episode_steps=max_episode_steps,
                                  out_dir=out_dir)


BENCHMARKS: dict[str, Benchmark] = {
    "metaworld": Benchmark(
        "metaworld", "corner", resolve_task, _metaworld_env, _metaworld_demos, partial(oracle_video_model, "metaworld"), CONFIGS / "metaworld_door_open.yaml",
        lambda task: [f"task={task}"], {}, avdc=True,
    ),
    "kitchen": Benchmark(
        "kitchen", None, _kitchen_task, _kitchen_env, _kitchen_demos, partial(oracle_video_model, "kitchen"), CONFIGS / "kitchen.yaml",
        lambda task: [f'env.tasks=["{task}"]'],
        {"resolve": kitchen_scene, "env_factories": kitchen_env_factories, "action_spec": kitchen_action_spec()}, avdc=False,
    ),
    "libero": Benchmark(
        "libero", "agentview", _libero_task, _libero_env, _libero_demos, partial(oracle_video_model, "libero"), CONFIGS / "libero_scene.yaml",
        lambda task: [f"env.task={_libero_scene_of(task)}", f"env.tasks=[{task}]"],
        {"resolve": resolve_scene, "env_factories": libero_env_factories, "action_spec": libero_action_spec()}, avdc=False,
    ),
    # its episodes, plans and policy as examples/objectnav.py's config has them (50 steps, 3 per plan frame, one action per
    # call); the studio's three targets unless the command line names others
    "objectnav": Benchmark(
        "objectnav", None, _objectnav_task, _objectnav_env, _objectnav_demos, partial(oracle_video_model, "objectnav"), CONFIGS / "objectnav.yaml",
        lambda task: [f"env.scene={task.split('/')[0]}"],
        {"resolve": objectnav_scene, "build": make_objectnav_experiment, "load_kwargs": {"shorthands": OBJECTNAV_WORDS, "task_key": "scene"}},
        avdc=False, discrete=True,
        compare_words=('run.tasks=["studio/office chair","studio/red box","studio/medkit"]', "run.methods=[bc,gcbc,mt_bc,ours]", "env.max_episode_steps=50",
                       "demos.max_episode_steps=50", "policy.preset=nav_small", "policy.horizon=1", "eval.steps_per_subgoal=3",
                       "eval.max_episode_steps=50"),
        shared={"env": ("image_size", "max_episode_steps"), "policy": ("preset", "horizon"),
                "eval": ("n_episodes", "seed", "steps_per_subgoal", "max_episode_steps", "n_videos")},
        ours_run=lambda task: task.split("/")[0],
    ),
}


def benchmark(name: str) -> Benchmark:
    """The :class:`Benchmark` called ``name``, or a one-line ``ValueError`` naming the known ones.

    Examples:
        >>> benchmark("kitchen").name
        'kitchen'
        >>> benchmark("calvin")
        Traceback (most recent call last):
        ...
        ValueError: env='calvin' is unknown; use one of ['kitchen', 'libero', 'metaworld', 'objectnav']
    """
    if name not in BENCHMARKS:
        raise ValueError(f"env={name!r} is unknown; use one of {sorted(BENCHMARKS)}")
    return BENCHMARKS[name]

