"""``eval_only=true``: a run's last checkpoint scored with this call's ``eval`` section and plans, into a folder of its own."""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path
from typing import Any

from torchrl_vg.experiment.components import Experiment

logger = logging.getLogger(__name__)


def eval_only_folder(cfg: dict[str, Any], iteration: int) -> Path:
    """``<out_dir>/eval_only/iter_<it>_<steps per frame>x<max steps>_<n>ep_seed<seed>_<plans>``: the protocol and the
    plans' source are in the name, so that one checkpoint is scored with the oracle, then with a trained model. How the
    plans are made is in it too (``_edit<s>``, ``_closed`` for ``video.closed_loop``, ``_consensus<K>``), and how the
    diffusion policy samples (``_trailing`` / ``_leading``: ``policy.timestep_spacing``), so that one checkpoint scored two ways is two
    folders (a paired comparison), not one overwritten.

    Examples:
        >>> cfg = {"run": {"out_dir": "runs/x"}, "video": {"model": "runs/vm/video_model.pt", "edit": 0.5},
        ...        "eval": {"steps_per_subgoal": 40, "max_episode_steps": 336, "n_episodes": 25, "seed": 1000}}
        >>> eval_only_folder(cfg, 2500).as_posix()
        'runs/x/eval_only/iter_002500_40x336_25ep_seed1000_vm_edit0.5'
        >>> cfg["video"] |= {"model": "trained", "edit": None, "closed_loop": True}
        >>> eval_only_folder(cfg, 2500).name
        'iter_002500_40x336_25ep_seed1000_trained_closed'
        >>> eval_only_folder(cfg | {"policy": {"kind": "diffusion", "timestep_spacing": "trailing"}}, 2500).name
        'iter_002500_40x336_25ep_seed1000_trained_closed_trailing'
    """
    choice, e = str(cfg["video"]["model"]), cfg["eval"]
    if choice in ("oracle", "trained", "nearest"):
        source = choice
    elif choice.startswith("nearest:"):
        source = f"nearest-{Path(choice.removeprefix('nearest:')).name}"
    else:  # a checkpoint: its folder (and its name when not the default)
        file = Path(choice.removeprefix("avdc:"))
        source = "-".join(n for n in (file.parent.name, "" if file.stem == "video_model" else file.stem) if n) or "model"
    v = cfg["video"]
    source += "" if v["edit"] is None else f"_edit{v['edit']:g}"
    source += ("_closed" if v.get("closed_loop") else "") + (f"_consensus{v['consensus']}" if (v.get("consensus") or 1) > 1 else "")
    policy = cfg.get("policy", {})  # the diffusion policy's sampler (folders of runs before the key have no suffix: leading)
    spacing = policy.get("timestep_spacing") if policy.get("kind", "diffusion") == "diffusion" else None
    source += f"_{spacing}" if spacing else ""
    budget = "-".join(map(str, e["steps_per_subgoal"])) if isinstance(e["steps_per_subgoal"], list) else e["steps_per_subgoal"]
    name = f"iter_{iteration:06d}_{budget}x{e['max_episode_steps']}_{e['n_episodes']}ep_seed{e['seed']}_{source}"
    return Path(cfg["run"]["out_dir"]) / "eval_only" / name


def score_checkpoint(experiment: Experiment) -> dict[str, Any]:
    """Evaluates the EMA policy of a trainer that loaded its checkpoint into :func:`eval_only_folder` (emptied first);
    writes and returns ``eval_only.json``: iteration, step, video, eval, result and the run's own exploration.
    (``tests/experiment/test_eval_only.py`` runs it.)"""
    trainer, collector, cfg = experiment.trainer, experiment.collector, experiment.cfg
    folder = eval_only_folder(cfg, trainer.iteration)
    shutil.rmtree(folder, ignore_errors=True)  # the same evaluation again: no videos left from the last one
    trainer.actor.eval()
    result = experiment.evaluate_into(trainer.env_policy(), folder)
    experiment.shutdown()
    summary = {"iteration": trainer.iteration, "step": trainer.step, "video": str(cfg["video"]["model"]), "eval": cfg["eval"], "result": result,
               "exploration": collector.summary()}  # the run's own exploration, from its checkpoint
    (folder / "eval_only.json").write_text(json.dumps(summary, indent=2))
    logger.info("eval only at iteration %d: success %.0f%%; results: %s", trainer.iteration, 100 * result["success_rate"], folder.resolve())
    return summary
