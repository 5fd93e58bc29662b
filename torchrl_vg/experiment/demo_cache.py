"""A folder of a task's action-free expert demos, recorded there once and read by every later run."""

from __future__ import annotations

import logging
import shutil
from pathlib import Path
from typing import Any

from torchrl_vg.data import load_expert_episodes, record_expert_episodes

logger = logging.getLogger(__name__)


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
    if any(demo_dir.glob("*.npz")):
        episodes = load_expert_episodes(demo_dir, task=env["task"]).episodes
        if len(episodes) < d["n_episodes"]:
            logger.warning("demos.n_episodes=%d but %s holds %d of %s: using those (delete the folder to record %d)",
                           d["n_episodes"], demo_dir, len(episodes), env["task"], d["n_episodes"])
        return episodes
    logger.info("recording %d action-free expert demos in %s (about %.0f s)", d["n_episodes"], demo_dir, 1.5 * d["n_episodes"])
    partial = demo_dir.with_name(demo_dir.name + ".partial")  # renamed when complete: a killed recording is not reused
    shutil.rmtree(partial, ignore_errors=True)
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
