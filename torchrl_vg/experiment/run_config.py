"""The config of a run of the main example: its words, a resumed run's own ``config.json``, the checks.

A run is configured by a flat YAML file (``configs/metaworld_door_open.yaml``), its presets and
ablations, and ``section.key=value`` words (see :func:`torchrl_vg.config.load_experiment_config`).
A resumed or re-scored run (``resume=true`` / ``eval_only=true``) starts from the ``config.json`` it
was started with and refuses words that change what its checkpoint was built for
(:data:`FIXED_ON_RESUME`). Every value that would fail late (after demos, a video model or hours of
training) is checked here, with the fix in the message.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from torchrl_vg.config import load_experiment_config
from torchrl_vg.envs import resolve_task
from torchrl_vg.experiment.policy import MLP_PRESETS
from torchrl_vg.modules import PRESETS

#: what a checkpoint's weights were built for: a resumed or re-scored run refuses words that change them
FIXED_ON_RESUME = ("env.image_size", "env.camera", "policy.kind", "policy.preset", "policy.horizon", "policy.goal_size")
#: the short command-line words and the keys they set
SHORTHANDS = {
    "preset": "run.preset",
    "ablation": "run.ablation",
    "video": "video.model",
    "task": "env.task",
    "out_dir": "run.out_dir",
    "resume": "run.resume",
    "eval_only": "run.eval_only",
    "device": "run.device",
    "seed": "run.seed",
}
VIDEO_CHOICES = ("trained", "oracle", "nearest")


def default_preset() -> str:
    """The preset of ``preset=auto``: ``paper`` where CUDA is available, ``small`` otherwise.

    Examples:
        >>> default_preset() in ("paper", "small")
        True
    """
    return "paper" if torch.cuda.is_available() else "small"


def metaworld_task(name: str) -> str:
    """The Meta-World v3 task that ``name`` names (the main example's ``env.task``), with the fix when it names none.

    Examples:
        >>> metaworld_task("door-open")
        'door-open-v3'
    """
    try:
        return resolve_task(name)
    except ValueError:
        raise ValueError(f"task={name!r} is not a Meta-World v3 task; e.g. door-open-v3, handle-press-v3") from None


def load_run_config(path: str | Path, argv: Sequence[str] = (), *, choose_preset: Callable[[], str] = default_preset,
                    shorthands: Mapping[str, str] = SHORTHANDS, resolve: Callable[[str], str] = metaworld_task,
                    task_key: str = "task") -> dict[str, Any]:
    """The checked config of a run: the YAML at ``path``, its preset and ablation, then the words ``argv``
    (a resumed or re-scored run: its own ``config.json`` in ``run.out_dir``, then the words). ``env.task``
    (``env[task_key]``) comes back resolved (``door-open`` -> ``door-open-v3``), one name for the caches and the demos' files.
    Another env's example gives its own command-line ``shorthands`` and ``resolve`` (``env.task`` -> its
    canonical name, a one-line ValueError when it names nothing), e.g. LIBERO's scenes; ``task_key`` is the
    ``env`` key that names what a run learns (object navigation's: ``scene``).

    Raises:
        ValueError: an unknown word, key, preset, task, video model or logging mode, or a word that
            changes a resumed run's task or one of :data:`FIXED_ON_RESUME`.

    Examples:
        >>> import tempfile, torchrl_vg
        >>> config = Path(torchrl_vg.__file__).parents[1] / "configs" / "metaworld_door_open.yaml"  # the main example's
        >>> with tempfile.TemporaryDirectory() as d:
        ...     cfg = load_run_config(config, ["preset=smoke", "task=door-open", f"out_dir={d}"])
        ...     save_config(cfg, Path(d) / "config.json")
        ...     again = load_run_config(config, ["resume=true", f"out_dir={d}"])  # the run's own config.json, then the words
        ...     try:
        ...         load_run_config(config, ["resume=true", "policy.preset=paper", f"out_dir={d}"])
        ...     except ValueError as err:
        ...         print(err)
        policy.preset='paper' differs from the run's own 'small' (in its config.json): its checkpoint was built with that; drop the word or use another out_dir
        >>> cfg["env"]["task"], again["run"]["preset"], again["run"]["resume"]
        ('door-open-v3', 'smoke', True)
    """
    cfg = load_experiment_config(path, argv, shorthands=shorthands, choose_preset=choose_preset)
    saved = Path(cfg["run"]["out_dir"]) / "config.json"
    own = json.loads(saved.read_text()) if (cfg["run"]["resume"] or cfg["run"]["eval_only"]) and saved.is_file() else None
    if own is not None:
        # a resumed or re-scored run keeps the config it was started with; this command line's words go on top
        cfg = load_experiment_config(path, argv, shorthands=shorthands, choose_preset=choose_preset, saved=own, fixed=FIXED_ON_RESUME)
    check_run_config(cfg, own, resolve=resolve, task_key=task_key)
    return cfg


def check_run_config(cfg: dict[str, Any], own: Mapping[str, Any] | None = None, *, resolve: Callable[[str], str] = metaworld_task,
                     task_key: str = "task") -> None:
    """Resolves ``cfg["env"][task_key]`` in place (``resolve``: Meta-World's task names by default) and checks the values
    that would fail late; ``own`` is a resumed run's saved config (its task must be the same). ``policy.preset`` is
    checked among its ``policy.kind``'s presets (the diffusion actor's, or ``kind=mlp``'s).

    Examples:
        >>> cfg = {"env": {"task": "door-open"}, "video": {"model": "orcale"}, "policy": {"preset": "small"}, "log": {"wandb_mode": "offline"}}
        >>> try:
        ...     check_run_config(cfg)
        ... except ValueError as err:
        ...     print(str(err)[:45])
        video='orcale' is neither a choice nor a file
        >>> cfg["env"]["task"]
        'door-open-v3'
    """
    env = cfg["env"]
    env[task_key] = resolve(env[task_key])
    if own is not None and env[task_key] != resolve(own["env"][task_key]):  # compared once both are resolved (door-open = door-open-v3)
        raise ValueError(f"{task_key}={env[task_key]} differs from the run's own {own['env'][task_key]} (in its config.json); drop the word or "
                         "use another out_dir")
    choice = str(cfg["video"]["model"])
    if choice.startswith("diffusers:") and not (Path(choice.removeprefix("diffusers:")) / "model_index.json").is_file():
        raise ValueError(f"video={choice!r}: no diffusers pipeline there (no model_index.json): save one with "
                         "pipeline.save_pretrained(<folder>) where the Hub is reachable and copy the folder here")
    if choice not in VIDEO_CHOICES and not choice.startswith(("nearest:", "avdc:", "diffusers:")) and not Path(choice).is_file():
        raise ValueError(f"video={choice!r} is neither a choice nor a file: use trained | oracle | nearest[:<demo dir>] | "
                         "avdc:<model-24.pt> | diffusers:<pipeline folder> | <a checkpoint of examples/train_video_model.py>")
    presets = MLP_PRESETS if cfg["policy"].get("kind") == "mlp" else PRESETS
    if cfg["policy"]["preset"] not in presets:
        raise ValueError(f"policy.preset={cfg['policy']['preset']!r} is unknown; use one of {sorted(presets)}")
    if cfg["log"]["wandb_mode"] not in ("offline", "online"):
        raise ValueError(f"log.wandb_mode={cfg['log']['wandb_mode']!r} must be offline or online (drop wandb from log.backends to turn it off)")


def save_config(cfg: Mapping[str, Any], path: str | Path) -> None:
    """Writes a run's ``config.json``, without the one-call words (resume, eval_only) that a later call gives again.

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     save_config({"run": {"resume": True, "eval_only": False, "seed": 1}}, Path(d) / "config.json")
        ...     json.loads((Path(d) / "config.json").read_text())
        {'run': {'resume': False, 'eval_only': False, 'seed': 1}}
    """
    Path(path).write_text(json.dumps({**cfg, "run": {**cfg["run"], "resume": False, "eval_only": False}}, indent=2))

