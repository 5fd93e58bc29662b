"""A folder of a task's action-free expert demos, recorded there once and read by every later run.

Meta-World's come from its scripted experts; LIBERO's (a config whose ``demos`` section has ``hdf5_dir``) from
LIBERO's own demonstration files of the scene's tasks, converted once to the same ``.npz`` episodes, or from our scripted
pick-and-place expert (``demos.source: expert``, :func:`libero_demo_source`); the kitchen's (``demos.source: kitchen``)
from its scripted expert, for each of ``env.tasks``; object navigation's (``demos.source: objectnav``) from its scripted
expert, for each target of ``env.scene``."""

from __future__ import annotations

import dataclasses
import logging
import shutil
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from torchrl_vg.data import load_expert_episodes, record_expert_episodes, record_kitchen_demos, record_libero_demos, save_expert_episode

logger = logging.getLogger(__name__)
#: where a LIBERO run's demos come from (``demos.source``)
LIBERO_DEMO_SOURCES = ("auto", "hdf5", "expert")


def libero_demo_source(demos: dict[str, Any]) -> str | None:
    """Where a LIBERO config's demos come from: ``hdf5`` (LIBERO's files in ``demos.hdf5_dir``) or ``expert``
    (:func:`~torchrl_vg.data.record_libero_demos`); ``auto`` is ``hdf5`` when ``hdf5_dir`` is set. ``None`` for a config
    of another benchmark (no ``hdf5_dir`` key).

    Examples:
        >>> libero_demo_source({"hdf5_dir": None}), libero_demo_source({"hdf5_dir": "lb90", "source": "auto"})
        ('expert', 'hdf5')
        >>> libero_demo_source({"source": "kitchen"}) is None
        True
    """
    if "hdf5_dir" not in demos:
        return None
    source = demos.get("source", "auto")
    if source not in LIBERO_DEMO_SOURCES:
        raise ValueError(f"demos.source={source!r} is unknown for LIBERO; use one of {list(LIBERO_DEMO_SOURCES)}")
    if source == "expert" and demos["hdf5_dir"]:
        raise ValueError(f"demos.source=expert records the scripted expert's demos but demos.hdf5_dir={demos['hdf5_dir']} is set: "
                         "use demos.source=auto (or hdf5) to read those files, or drop hdf5_dir")
    return ("hdf5" if demos["hdf5_dir"] else "expert") if source == "auto" else source


def demo_episodes(cfg: dict[str, Any], demo_dir: str | Path) -> list:
    """The task's action-free demos in ``demo_dir``, recorded there first when it has none (``demos.n_episodes``
    episodes of ``env.task`` at ``env.image_size``, seeded by ``run.seed``). The recording goes to a
    ``.partial`` folder renamed when complete, so a killed recording is never reused.

    Examples:
        >>> import tempfile
        >>> cfg = {"env": {"task": "door-open-v3", "image_size": 16, "camera": "corner"},
        ...        "demos": {"n_episodes": 1, "max_episode_steps": 200}, "run": {"seed": 0}}
        >>> with tempfile.TemporaryDirectory() as d:
        ...     first = demo_episodes(cfg, Path(d) / "demos")  # recorded
        ...     again = demo_episodes(cfg, Path(d) / "demos")  # read back
        >>> len(again), tuple(again[0].frames.shape[1:]), bool((again[0].frames == first[0].frames).all())
        (1, (3, 16, 16), True)
    """
    env, d = cfg["env"], cfg["demos"]
    demo_dir = Path(demo_dir)
    libero = "hdf5_dir" in d  # LIBERO: the scene's tasks from LIBERO's files, n_episodes of each
    kitchen = d.get("source") == "kitchen"  # the kitchen: env.tasks' subtasks from its scripted expert, n_episodes of each
    nav = d.get("source") == "objectnav"  # object navigation: env.scene's three targets from its scripted expert, n_episodes of each
    if any(demo_dir.glob("*.npz")):
        episodes = load_expert_episodes(demo_dir, task=None if libero or kitchen or nav else env["task"]).episodes
        if libero:
            from torchrl_vg.envs.libero import scene_tasks

            episodes = _episodes_of(episodes, scene_tasks(env["task"], env["tasks"]), demo_dir, redo="convert (or record) the scene's demos again")
        elif kitchen:
            episodes = _episodes_of(episodes, env["tasks"], demo_dir)
        elif nav:
            from torchrl_vg.envs.objectnav import SCENES, objectnav_task

            episodes = _episodes_of(episodes, [objectnav_task(env["scene"], target)[0] for target in SCENES[env["scene"]]], demo_dir)
        elif len(episodes) < d["n_episodes"]:
            logger.warning("demos.n_episodes=%d but %s holds %d of %s: using those (delete the folder to record %d)",
                           d["n_episodes"], demo_dir, len(episodes), env["task"], d["n_episodes"])
        return episodes
    partial = demo_dir.with_name(demo_dir.name + ".partial")  # renamed when complete: a killed recording is not reused
    shutil.rmtree(partial, ignore_errors=True)
    if libero:
        episodes = libero_demo_episodes(cfg, partial)
    elif kitchen:
        logger.info("recording %d scripted-expert demos of each of %s in %s", d["n_episodes"], env["tasks"], demo_dir)
        episodes = [ep for task in env["tasks"] for ep in record_kitchen_demos(
            task, d["n_episodes"], image_size=env["image_size"], seed=cfg["run"]["seed"], max_episode_steps=d["max_episode_steps"],
            out_dir=partial).episodes]
    elif nav:
        from torchrl_vg.envs.objectnav import SCENES, record_objectnav_demos  # (imports MiniWorld's GL only when used)

        logger.info("recording %d scripted-expert demos of each target of %s in %s", d["n_episodes"], env["scene"], demo_dir)
        episodes = [ep for target in SCENES[env["scene"]] for ep in record_objectnav_demos(
            env["scene"], target, d["n_episodes"], image_size=env["image_size"], seed=cfg["run"]["seed"],
            max_episode_steps=d["max_episode_steps"], out_dir=partial).episodes]
    else:
        logger.info("recording %d action-free expert demos in %s (about %.0f s)", d["n_episodes"], demo_dir, 1.5 * d["n_episodes"])
        episodes = record_expert_episodes(
            env["task"], d["n_episodes"], image_size=env["image_size"], camera=env["camera"],
            seed=cfg["run"]["seed"], max_episode_steps=d["max_episode_steps"], out_dir=partial,
        ).episodes
    if demo_dir.exists() and any(demo_dir.iterdir()):  # a folder with other files: move the demos in
        for file in sorted(partial.iterdir()):
            file.rename(demo_dir / file.name)
        partial.rmdir()
    else:
        shutil.rmtree(demo_dir, ignore_errors=True)
        partial.rename(demo_dir)
    return episodes


def _episodes_of(episodes: list, wanted: list[str], demo_dir: Path, redo: str = "record them") -> list:
    """The episodes of the ``wanted`` tasks among a cached folder's; tasks with none are named in a one-line error
    with the fix (``redo``: what deleting the folder does).

    Examples:
        >>> from types import SimpleNamespace as Ep
        >>> [ep.task for ep in _episodes_of([Ep(task="a"), Ep(task="b")], ["a"], Path("demos"))]
        ['a']
        >>> try:
        ...     _episodes_of([Ep(task="a")], ["a", "c"], Path("demos"))
        ... except ValueError as err:
        ...     print(err)
        demos holds no demos of ['c']: delete the folder to record them, or set video.cache_dir=<another folder>
    """
    missing = [t for t in wanted if not any(ep.task == t for ep in episodes)]
    if missing:
        raise ValueError(f"{demo_dir} holds no demos of {missing}: delete the folder to {redo}, or set video.cache_dir=<another folder>")
    return [ep for ep in episodes if ep.task in wanted]


def libero_demo_episodes(cfg: dict[str, Any], out_dir: str | Path) -> list:
    """The first ``demos.n_episodes`` demos of each task of the scene ``env.task`` (``env.tasks``: all four when
    null) from LIBERO's files ``<demos.hdf5_dir>/<task>_demo.hdf5``, at ``env.image_size``, saved to ``out_dir``
    as ``.npz`` episodes: frames rendered again from the recorded states by the env's renderer
    (``demos.rerender``), else LIBERO's recorded ``demos.image_key`` frames resized. Nothing is downloaded.
    With ``demos.source: expert`` (or ``auto`` and no ``hdf5_dir``), :func:`~torchrl_vg.data.record_libero_demos`
    records them instead, seeded by ``run.seed``.

    Raises:
        ValueError: ``demos.source=hdf5`` and ``demos.hdf5_dir`` is not set; FileNotFoundError: a task's file is missing.

    Examples:
        >>> import tempfile
        >>> cfg = {"env": {"task": "LIVING_ROOM_SCENE6", "tasks": [2], "image_size": 16},
        ...        "demos": {"source": "hdf5", "hdf5_dir": None, "n_episodes": 2, "rerender": False, "image_key": "agentview_rgb"}}
        >>> try:
        ...     libero_demo_episodes(cfg, tempfile.mkdtemp())
        ... except ValueError as err:
        ...     print(str(err)[:51])
        demos.hdf5_dir=None: demos.source=hdf5 reads LIBERO
    """
    from torchrl_vg.envs.libero import read_libero_demos, render_libero_demos, scene_tasks
    from torchrl_vg.video.resized import resize_frames

    env, d = cfg["env"], cfg["demos"]
    if libero_demo_source(d) == "expert":
        tasks = scene_tasks(env["task"], env["tasks"])
        logger.info("recording %d scripted-expert demos of each of %d LIBERO tasks in %s", d["n_episodes"], len(tasks), out_dir)
        return [ep for task in tasks for ep in record_libero_demos(
            task, d["n_episodes"], image_size=env["image_size"], camera=env.get("camera", "agentview"), seed=cfg["run"]["seed"],
            max_episode_steps=d.get("max_episode_steps", 200), out_dir=out_dir).episodes]
    if not d["hdf5_dir"]:
        raise ValueError(f"demos.hdf5_dir={d['hdf5_dir']}: demos.source=hdf5 reads LIBERO's demonstration files; set demos.hdf5_dir="
                         "<the folder of libero_90's <task>_demo.hdf5 files> (LIBERO's dataset, downloaded elsewhere), or demos.source=expert")
    folder, out = Path(d["hdf5_dir"]), Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    episodes = []
    for task in tqdm(scene_tasks(env["task"], env["tasks"]), desc="LIBERO demos", leave=False):
        file = folder / f"{task}_demo.hdf5"
        if not file.is_file():
            raise FileNotFoundError(f"{file} is missing: demos.hdf5_dir must hold LIBERO's libero_90 file of each task of {env['task']}")
        if d["rerender"]:
            demos = render_libero_demos(file, task, image_size=env["image_size"], n_episodes=d["n_episodes"]).episodes
        else:
            demos = read_libero_demos(file, image_key=d["image_key"]).episodes[: d["n_episodes"]]
            demos = [dataclasses.replace(ep, task=task, frames=resize_frames(ep.frames, env["image_size"])) for ep in demos]
        logger.info("LIBERO demos: %d of %s from %s", len(demos), task, file)
        for i, episode in enumerate(demos):
            save_expert_episode(episode, out / f"{task}_{i:04d}.npz")
        episodes.extend(demos)
    return episodes
