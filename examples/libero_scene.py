"""Video-guided exploration on LIBERO: one scene's four tasks, one multi-task policy (Algorithm 1 of Luo & Du, 2025).

    python examples/libero_scene.py                                                       # scene 5, a video model trained on the scripted expert's demos
    python examples/libero_scene.py video=oracle                                          # the scripted expert's plans (an upper bound)
    python examples/libero_scene.py demos.hdf5_dir=<libero_90 folder>                     # a video model trained on LIBERO's own demos
    python examples/libero_scene.py scene=scene6 video=nearest demos.hdf5_dir=<folder>     # plans retrieved from the demos
    python examples/libero_scene.py preset=small video=<checkpoint.pt> out_dir=runs/lb5     # a trained video model's checkpoint
    python examples/libero_scene.py out_dir=runs/lb5 eval_only=true                        # score a run's checkpoint again

Top to bottom, every part a torchrl_vg component built from a section of ``configs/libero_scene.yaml``, the main example's
machinery (``torchrl_vg.experiment.make_experiment``) with LIBERO's envs:
  1. the envs (make_libero_envs): task text -> env factory for each task of the scene, per episode kind; the
     video-guided ones also give the wrist camera's depth to the release's grasp primitive (explore.grasp_primitive,
     with the probe explore.grasp_probe: calibrated on our renders in the presets);
  2. the video model: trained on the frames of 20 demos per task (the paper's count): LIBERO's own demonstrations
     (demos.hdf5_dir) or, without them, our scripted pick-and-place expert's (record_libero_demos); retrieval from
     them (video=nearest); the oracle (video=oracle: that expert in a copy of the task, from the episode's exact
     state); or a checkpoint.
  3. the goal-conditioned chunked diffusion policy (the paper's table), one for the scene's tasks;
  4. one replay buffer for the tasks and the collector on the paper's LIBERO schedule (n_r = 50, n_r' = 2 per task,
     random chunks with orientation means in +-0.01);
  5. Algorithm 1, written out below with the trainer's phases;
  6. the results: success per task (25 episodes each) and the scene's mean, as a table; results.json.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

from torchrl_vg.acceleration import resolve_device
from torchrl_vg.envs.libero import libero_action_spec, resolve_scene, scene_tasks
from torchrl_vg.experiment import SHORTHANDS, RunFolder, load_run_config, make_experiment, score_checkpoint
from torchrl_vg.experiment.benchmarks import libero_env_factories

log = logging.getLogger("libero_scene")
CONFIG = Path(__file__).resolve().parent.parent / "configs" / "libero_scene.yaml"
WORDS = {k: v for k, v in SHORTHANDS.items() if k != "task"} | {"scene": "env.task"}


def scene_table(scene: str, result: dict, tasks) -> str:
    """The paper-style table of one evaluation: success per task (its text) and the scene's mean (markdown)."""
    rows = [f"| {task} | {100 * result[task]:.1f} |" for task in tasks]
    return "\n".join([f"| {scene} | success (%) |", "|---|---|", *rows, f"| mean | {100 * result['success_rate']:.1f} |"])


def main(argv: list[str]) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    # The config: the YAML, its preset and ablation, then the words (a resumed run: its own config.json), checked.
    cfg = load_run_config(CONFIG, argv, shorthands=WORDS, resolve=resolve_scene)
    run, env, ex, tr, e = cfg["run"], cfg["env"], cfg["explore"], cfg["train"], cfg["eval"]
    device = resolve_device(run["device"])
    folder = RunFolder.open(cfg)  # one run per out_dir, checked before any long phase
    tasks = scene_tasks(env["task"], env["tasks"])
    log.info("preset %s, ablation %s, video %s, scene %s (%d tasks), grasp primitive %s, device %s -> %s", run["preset"], run["ablation"],
             cfg["video"]["model"], env["task"], len(tasks), "on" if ex["grasp_primitive"] else "off", device, folder.path.resolve())

    # 1. Task text -> env factory, per episode kind (its step limit); the video-guided envs give the grasp primitive its depth,
    #    and every env its exact sim state when the oracle plans from it.
    make_envs = libero_env_factories(cfg)

    # 2-4. Seeded by run.seed: x.video_model (frozen from here on), x.policy (actor, loss, EMA, env_policy), x.buffer (shared
    #      by the tasks), x.collector (the grasp primitive around the acting policy) and x.trainer (evaluating every task).
    x = make_experiment(cfg, device, make_envs=make_envs, action_spec=libero_action_spec())
    trainer = x.trainer
    folder.resume(trainer)  # resume=true / eval_only=true: the checkpoint's weights, buffer, schedule and RNG states
    if run["eval_only"]:
        summary = score_checkpoint(x)
        log.info("scene table (eval only):\n%s", scene_table(env["task"], summary["result"], x.envs["eval"]))
        return summary

    # 5. Algorithm 1.
    log.info("phases: %d random episodes per task, %d warm-start updates, %d iterations with a video-guided episode per task every %s "
             "and %d random ones every %s; evaluation every %d iterations (%d episodes per task)", ex["n_random_init"], tr["warm_start_steps"],
             tr["iterations"], ex["video_every"] or "never", ex["n_random_extra"], ex["random_every"], tr["eval_every"], e["n_episodes"])
    trainer.bootstrap()                   # n_r random-chunk episodes per task
    for step in trainer.steps():          # N_r warm-start updates on random data, then N iterations
        metrics = trainer.collect()       # after the warm start: a video-guided episode per task every q_v, n_r' random ones every q_r
        metrics.update(trainer.update())  # the diffusion loss on relabelled slices (x_t, a_t:t+h, x_t+h) of any task
        trainer.finish_step(metrics)      # logs; an evaluation of every task every eval_every iterations, checkpoints

    # 6. Results: results.json (the last evaluation per task, exploration, buffer, history), eval/iter_*/task_*/ and the table.
    results = folder.finish(x)
    if x.grasp is not None:  # grasps fired in this process's video-guided episodes (a resumed run counts from its restart)
        on_workers = ex["ray"] or (x.collector.num_workers > 1 and len(tasks) > 1)  # the video episodes ran on workers' copies
        results["grasps"] = None if on_workers else x.grasp.grasps
        if on_workers:
            log.info("grasps: not counted (the video-guided episodes ran on worker processes)")
        (folder.path / "results.json").write_text(json.dumps(results, indent=2, default=str))
    if results["final"]:
        table = scene_table(env["task"], results["final"], x.envs["eval"])
        (folder.path / "scene_table.md").write_text(table + "\n")
        log.info("scene table:\n%s", table)
    return results


if __name__ == "__main__":
    try:
        main(sys.argv[1:])
    except KeyboardInterrupt as stop:  # Ctrl-C or kill: once training runs, the trainer has checkpointed the step it stopped at
        log.warning("interrupted (%s); %s", stop or "before training", RunFolder.resume_hint(CONFIG, sys.argv[1:], shorthands=WORDS, resolve=resolve_scene))
        sys.exit(130)
