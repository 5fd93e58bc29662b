"""Video-guided exploration in the Franka kitchen: its subtasks with a scripted expert, one multi-task policy (Algorithm 1).

    python examples/kitchen.py                                   # slide cabinet + light switch, plans retrieved from the demos
    python examples/kitchen.py video=trained out_dir=runs/kt     # a video model trained on the expert's demos (frames only)
    python examples/kitchen.py video=oracle out_dir=runs/ko      # the expert's plans from each episode's own state
    python examples/kitchen.py out_dir=runs/kt eval_only=true    # score a run's checkpoint again

The kitchen (gymnasium-robotics' FrankaKitchen-v1) stands in for the paper's Calvin tasks. Top to bottom, every part a
torchrl_vg component built from a section of ``configs/kitchen.yaml``, the main example's machinery
(``torchrl_vg.experiment.make_experiment``) with the kitchen's envs:
  1. the envs (make_kitchen_envs): task text -> env factory for each subtask, per episode kind;
  2. the video model: retrieval from the scripted expert's demos (video=nearest: the kitchen starts from nearly one
     state, so the nearest demo is nearly an oracle's plan), a model trained on their frames, the oracle (the expert in
     a copy of the kitchen, KitchenOracle) or a checkpoint;
  3. the goal-conditioned chunked diffusion policy, one for the subtasks (9 joint velocities);
  4. one replay buffer and the collector on the paper's schedule;
  5. Algorithm 1 (the trainer's phases, as examples/metaworld_door_open.py writes them out);
  6. the results: success per subtask and their mean; results.json.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from torchrl_vg.acceleration import resolve_device
from torchrl_vg.envs.kitchen import kitchen_action_spec, kitchen_scene
from torchrl_vg.experiment import RunFolder, load_run_config, make_experiment, score_checkpoint
from torchrl_vg.experiment.benchmarks import kitchen_env_factories

log = logging.getLogger("kitchen")
CONFIG = Path(__file__).resolve().parent.parent / "configs" / "kitchen.yaml"


def main(argv: list[str]) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    cfg = load_run_config(CONFIG, argv, resolve=kitchen_scene)
    run, env = cfg["run"], cfg["env"]
    device = resolve_device(run["device"])
    folder = RunFolder.open(cfg)  # one run per out_dir, checked before any long phase
    log.info("preset %s, ablation %s, video %s, subtasks %s, device %s -> %s", run["preset"], run["ablation"], cfg["video"]["model"],
             env["tasks"], device, folder.path.resolve())

    # 1. Task text -> env factory for each subtask, per episode kind (its step limit); the oracle plans from their sim state.
    make_envs = kitchen_env_factories(cfg)

    # 2-4. Seeded by run.seed: the video model, the policy, the buffer shared by the subtasks, the collector, the trainer.
    x = make_experiment(cfg, device, make_envs=make_envs, action_spec=kitchen_action_spec())
    trainer = x.trainer
    folder.resume(trainer)  # resume=true / eval_only=true: the checkpoint's weights, buffer, schedule and RNG states
    if run["eval_only"]:
        return score_checkpoint(x)

    # 5. Algorithm 1: n_r random-chunk episodes per subtask, N_r warm-start updates, then N iterations (a video-guided
    #    episode per subtask every q_v, n_r' random ones every q_r, an evaluation of every subtask every eval_every).
    trainer.bootstrap()
    for step in trainer.steps():
        metrics = trainer.collect()
        metrics.update(trainer.update())
        trainer.finish_step(metrics)

    # 6. Results: results.json (the last evaluation per subtask, exploration, buffer, history), eval/iter_*/task_*/.
    results = folder.finish(x)
    if results["final"]:
        log.info("success per subtask: %s", {t: results["final"][t] for t in x.envs["eval"]})
    return results


if __name__ == "__main__":
    try:
        main(sys.argv[1:])
    except KeyboardInterrupt as stop:  # Ctrl-C or kill: once training runs, the trainer has checkpointed the step it stopped at
        log.warning("interrupted (%s); %s", stop or "before training", RunFolder.resume_hint(CONFIG, sys.argv[1:], resolve=kitchen_scene))
        sys.exit(130)
