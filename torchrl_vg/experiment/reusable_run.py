"""A run of the main example that a later call reuses: the sweeps (``examples/compare.py``, ``examples/ablations.py``)
call the same run again when they are stopped and started again, or asked for more methods.

A finished run (``results.json``) is reused when its ``config.json`` is the config this call would give it; a stopped
one (a checkpoint, no results) is resumed; a run with another config in that folder is an error naming the sections
that differ, so that no table mixes runs of different settings.
"""

from __future__ import annotations

import functools
import json
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from torchrl_vg.acceleration import resolve_device
from torchrl_vg.config import config_defaults, with_defaults
from torchrl_vg.experiment.components import make_experiment
from torchrl_vg.experiment.run_config import load_run_config, metaworld_task
from torchrl_vg.experiment.run_folder import RunFolder
from torchrl_vg.trainers import checkpoint_folder

logger = logging.getLogger(__name__)


def check_reusable(saved_file: Path, expected: dict, what: str = "a finished run with other settings", *, defaults: dict | None = None) -> None:
    """Raises unless the JSON ``saved_file`` (a finished run's settings or config) holds ``expected``;
    the error names the run folder, ``what`` it holds and the top-level sections that differ. ``defaults`` (a config
    file's base values, :func:`~torchrl_vg.config.config_defaults`) stand for the keys the saved file lacks (a run
    made before they existed ran with them), as a resumed run reads them.

    Examples:
        >>> import json, tempfile
        >>> saved = Path(tempfile.mkdtemp()) / "settings.json"
        >>> _ = saved.write_text(json.dumps({"train": {"lr": 1e-4}, "eval": {"seed": 1000}}))
        >>> check_reusable(saved, {"train": {"lr": 1e-4}, "eval": {"seed": 1000}})
        >>> try:
        ...     check_reusable(saved, {"train": {"lr": 3e-4}, "eval": {"seed": 1000}})
        ... except ValueError as err:
        ...     print(str(err).split(" holds ")[1])
        a finished run with other settings (train differ); use another out_dir, or delete that folder to train it again
    """
    saved = json.loads(saved_file.read_text()) if saved_file.exists() else None
    if saved is not None and defaults:
        saved = json.loads(json.dumps(with_defaults(saved, defaults)))  # as a resumed run reads it (JSON types: lists, not tuples)
    if saved != expected:
        changed = sorted(k for k in expected if saved is None or saved.get(k) != expected[k])
        raise ValueError(
            f"{saved_file.parent} holds {what} ({', '.join(changed)} differ); "
            "use another out_dir, or delete that folder to train it again"
        )


def run_or_reuse(config: str | Path, words: list[str], *, resolve: Callable[[str], str] = metaworld_task,
                 env_factories: Callable[[dict], Any] | None = None, action_spec=None, build: Callable[..., Any] | None = None,
                 load_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """The main example's run for ``config`` and ``words`` (which name its ``out_dir``), built from the library parts as
    the example builds it: reused when finished with the same config, resumed when stopped, else trained. Returns its
    ``results.json`` (see :meth:`RunFolder.finish`). Another env family's example (the kitchen's) gives its task
    resolver (``resolve``), ``env_factories`` (config -> the envs per episode kind) and ``action_spec``
    (:data:`~torchrl_vg.experiment.benchmarks.BENCHMARKS`' ``ours_kwargs``); the defaults are Meta-World's. An example
    whose parts differ gives its builder, ``build(cfg, device) -> Experiment`` (object navigation's
    :func:`~torchrl_vg.experiment.make_objectnav_experiment`), and the rest of its :func:`load_run_config` arguments
    (``load_kwargs``: its ``shorthands``, ``task_key``).

    Raises:
        ValueError: the folder holds a run with another config (the sections that differ are named).

    Examples:
        >>> import tempfile, torchrl_vg
        >>> config = Path(torchrl_vg.__file__).parents[1] / "configs" / "metaworld_door_open.yaml"
        >>> words = ["preset=smoke", "explore.n_random_init=1", "train.warm_start_steps=1", "train.iterations=2",
        ...          "eval.n_episodes=1", "eval.n_videos=0", f"out_dir={tempfile.mkdtemp()}"]
        >>> first = run_or_reuse(config, words)             # trained
        >>> run_or_reuse(config, words) == first            # reused: nothing trained again
        True
        >>> saved = Path(words[-1].split("=", 1)[1]) / "config.json"  # a run made before train.compile existed ran eagerly:
        >>> own = json.loads(saved.read_text()); del own["train"]["compile"]; _ = saved.write_text(json.dumps(own))
        >>> run_or_reuse(config, words) == first            # still the same run (the key's base value: false)
        True
    """
    load = functools.partial(load_run_config, config, resolve=resolve, **(load_kwargs or {}))
    cfg = load(words)
    out = Path(cfg["run"]["out_dir"])
    finished, stopped = out / "results.json", checkpoint_folder(out) is not None
    if finished.exists() or stopped:  # a run of an earlier call: reused only if it was made with the same config
        check_reusable(out / "config.json", json.loads(json.dumps(cfg)), f"a {'finished' if finished.exists() else 'stopped'} run with another config",
                       defaults=config_defaults(config))
    if finished.exists():
        logger.info("reusing the finished run %s", out)
        return json.loads(finished.read_text())
    if stopped:  # a run a killed call left: go on from its checkpoint
        cfg = load([*words, "resume=true"])
    folder = RunFolder.open(cfg)
    device = resolve_device(cfg["run"]["device"])
    if build is not None:
        experiment = build(cfg, device)
    else:
        experiment = make_experiment(cfg, device, make_envs=None if env_factories is None else env_factories(cfg), action_spec=action_spec)
    folder.resume(experiment.trainer)
    experiment.trainer.train()
    return json.loads(json.dumps(folder.finish(experiment), default=str))
