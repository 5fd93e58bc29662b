"""Video-guided exploration on object navigation: one scene's three targets, one multi-task policy (Algorithm 1).

    python examples/objectnav.py                                  # preset small (CPU), the studio scene, the oracle's plans
    python examples/objectnav.py preset=paper scene=house device=cuda out_dir=runs/nav_house
    python examples/objectnav.py video=trained out_dir=runs/nav_trained     # a video model trained on the expert's demos (cached)
    python examples/objectnav.py video=nearest out_dir=runs/nav_nearest     # plans retrieved from the expert's demos
    python examples/objectnav.py out_dir=runs/objectnav resume=true             # continue an interrupted run (eval_only=true: score it)

Top to bottom, every part a torchrl_vg component built from a section of ``configs/objectnav.yaml``
(``torchrl_vg.experiment.make_objectnav_experiment``, which ``examples/compare.py env=objectnav`` runs too):
  1. the envs (make_objectnav_envs): task text -> env factory for each target of the scene, with the poses
     (``sim_state``) the oracle plans from;
  2. the video model (make_video_model): the oracle (the scripted expert in a copy of the scene), retrieval from the
     expert's demos, a model trained on their frames (cached in video.cache_dir) or a checkpoint;
  3. the single-action goal-conditioned policy, the paper's navigation sizes (make_policy kind=mlp preset=nav);
  4. the replay buffer shared by the targets, and the collector: uniform random discrete actions
     (DiscreteChunkedRandomPolicy, chunks of 1 as in the paper) and video-guided episodes on the schedule;
  5. Algorithm 1 with the trainer's phases: bootstrap, warm start, collect / update / evaluate;
  6. the results: success per target (evaluate_tasks), history.json, results.json.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from torchrl_vg.acceleration import resolve_device
from torchrl_vg.envs.objectnav import objectnav_scene
from torchrl_vg.experiment import RunFolder, load_run_config
from torchrl_vg.experiment.objectnav_experiment import OBJECTNAV_WORDS, make_objectnav_experiment

log = logging.getLogger("objectnav")
CONFIG = Path(__file__).resolve().parent.parent / "configs" / "objectnav.yaml"


def main(argv: list[str]) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    cfg = load_run_config(CONFIG, argv, shorthands=OBJECTNAV_WORDS, resolve=objectnav_scene, task_key="scene")  # resume: its config.json under the words
    run = cfg["run"]
    folder = RunFolder.open(cfg)  # one run per out_dir: a new one needs an unused folder, resume=true its checkpoint
    out = folder.path
    log.info("preset %s, scene %s, video %s -> %s", run["preset"], cfg["env"]["scene"], cfg["video"]["model"], out.resolve())

    # 1-4: the envs, the video model, the policy, the buffer, the collector and the trainer (torchrl_vg.experiment.make_objectnav_experiment)
    x = make_objectnav_experiment(cfg, resolve_device(run["device"]))
    trainer = x.trainer
    folder.resume(trainer)  # resume=true: the checkpoint's weights, buffer, schedule and RNG states (eval_only: no buffer)
    if run["eval_only"]:
        scores = x.evaluate_into(x.policy.env_policy, out / "eval_only" / f"iter_{trainer.iteration:06d}")
        x.shutdown()
        log.info("eval only at iteration %d: %s", trainer.iteration, scores)
        return {"final": scores}

    # 5. Algorithm 1.
    trainer.bootstrap()                   # n_r random episodes per target
    for step in trainer.steps():
        metrics = trainer.collect()       # after the warm start: a video-guided episode per target every q_v, n_r' random every q_r
        metrics.update(trainer.update())  # cross-entropy on relabelled (x_t, a_t, x_t+h)
        trainer.finish_step(metrics)      # logs; evaluation every eval_every iterations

    # 6. Results: results.json (the last evaluation per target, exploration, buffer, history), eval/iter_*/task_*/.
    results = folder.finish(x)
    log.info("success per target: %s", {k: v for k, v in results["final"].items() if k != "iteration"})
    return results


if __name__ == "__main__":
    try:
        main(sys.argv[1:])
    except KeyboardInterrupt as stop:  # Ctrl-C or kill: once training runs, the trainer has checkpointed the step it stopped at
        log.warning("interrupted (%s); add resume=true to the same command to continue from its last checkpoint", stop or "before training")
        sys.exit(130)
