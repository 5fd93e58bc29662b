"""Video-guided exploration on Meta-World door-open, end to end (Algorithm 1 of Luo & Du, 2025).

    python examples/metaworld_door_open.py                       # the whole method, default preset
    python examples/metaworld_door_open.py preset=small video=oracle task=handle-press-v3 out_dir=runs/x
    python examples/metaworld_door_open.py out_dir=runs/x resume=true      # continue a killed run (its config.json)
    python examples/metaworld_door_open.py out_dir=runs/x eval_only=true video=<checkpoint.pt>   # score it with other plans

Top to bottom, every part a torchrl_vg component built from a section of
``configs/metaworld_door_open.yaml`` (``torchrl_vg.experiment.make_experiment``):
  1. the pixel env (make_metaworld_env) of each episode kind, keyed by the task's text;
  2. the video model: trained here from action-free demos (cached for the next run), loaded from a
     checkpoint, AVDC's released one, the oracle (the scripted expert in a copy of the simulator), or
     retrieval from the demos (``video=nearest``), or a diffusion model editing that retrieved plan;
  3. the goal-conditioned chunked diffusion policy, its EMA and its denoising loss (make_policy);
  4. the replay buffer of whole episodes with hindsight relabelling, and the collector that
     alternates random-chunk exploration and video-guided rollouts on the paper's schedule;
  5. Algorithm 1, written out below with the trainer's phases: bootstrap, warm start, then collect on
     schedule / update / evaluate / checkpoint (``VideoGuidedTrainer.train()`` runs the same phases);
  6. the results: success rate, videos (plan | rollout), the success curve, results.json.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from torchrl_vg.acceleration import resolve_device
from torchrl_vg.experiment import RunFolder, load_run_config, make_experiment, score_checkpoint

log = logging.getLogger("metaworld_door_open")
CONFIG = Path(__file__).resolve().parent.parent / "configs" / "metaworld_door_open.yaml"


def main(argv: list[str]) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    # The config: the YAML, its preset and ablation, then the words (a resumed run: its own config.json), checked.
    cfg = load_run_config(CONFIG, argv)
    run, ex, tr, e = cfg["run"], cfg["explore"], cfg["train"], cfg["eval"]
    device = resolve_device(run["device"])
    # One run per out_dir; a run to continue needs its checkpoint, a new one an unused folder (checked before any long phase).
    folder = RunFolder.open(cfg)
    log.info("preset %s, ablation %s, video %s, task %s, device %s -> %s", run["preset"], run["ablation"], cfg["video"]["model"],
             cfg["env"]["task"], device, folder.path.resolve())

    # 1-4. Seeded by run.seed: x.envs (random / video / eval factories), x.video_model (frozen from here on), x.policy
    #      (actor, loss, EMA, env_policy), x.buffer, x.collector and x.trainer (evaluating into eval/iter_*/).
    x = make_experiment(cfg, device)
    trainer = x.trainer
    folder.resume(trainer)  # resume=true / eval_only=true: the checkpoint's weights, buffer, schedule and RNG states
    if run["eval_only"]:  # score the checkpoint with this command line's eval section and plans, train nothing
        return score_checkpoint(x)

    # 5. Algorithm 1.
    log.info(
        "phases: %d random episodes (%d frames), %d warm-start updates, %d iterations with a video-guided episode every %s and "
        "%d random ones every %s; evaluation every %d iterations (%d episodes)",
        ex["n_random_init"], ex["n_random_init"] * cfg["env"]["max_episode_steps"], tr["warm_start_steps"], tr["iterations"],
        ex["video_every"] or "never", ex["n_random_extra"], ex["random_every"], tr["eval_every"], e["n_episodes"],
    )
    trainer.bootstrap()                   # n_r random episodes per task (a resumed run has them); the time budget starts here
    # The updates left: N_r warm-start updates on random data, then N iterations (a tqdm bar; the time budget ends the
    # loop; Ctrl-C or kill: a checkpoint of the step, then KeyboardInterrupt).
    for step in trainer.steps():
        metrics = trainer.collect()       # after the warm start: a video-guided episode every q_v, n_r' random ones every q_r
        metrics.update(trainer.update())  # the diffusion loss on relabelled slices (x_t, a_t:t+h, x_t+h): AdamW, clip, EMA
        trainer.finish_step(metrics)      # logs; an evaluation every eval_every iterations, a checkpoint every ckpt_every

    # 6. Results: results.json beside history.json, success_curve.png, eval/iter_*/ (videos) and checkpoints/.
    return folder.finish(x)


if __name__ == "__main__":
    try:
        main(sys.argv[1:])
    except KeyboardInterrupt as stop:  # Ctrl-C or kill: once training runs, the trainer has checkpointed the step it stopped at
        log.warning("interrupted (%s); %s", stop or "before training", RunFolder.resume_hint(CONFIG, sys.argv[1:]))
        sys.exit(130)
