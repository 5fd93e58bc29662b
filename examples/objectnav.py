"""Video-guided exploration on object navigation: one scene's three targets, one multi-task policy (Algorithm 1).

    python examples/objectnav.py                                  # preset small (CPU), the studio scene, the oracle's plans
    python examples/objectnav.py preset=paper scene=house device=cuda out_dir=runs/nav_house
    python examples/objectnav.py video=trained out_dir=runs/nav_trained     # a video model trained on the expert's demos (cached)
    python examples/objectnav.py video=nearest out_dir=runs/nav_nearest     # plans retrieved from the expert's demos
    python examples/objectnav.py out_dir=runs/objectnav resume=true             # continue an interrupted run (eval_only=true: score it)

Top to bottom, every part a torchrl_vg component built from a section of ``configs/objectnav.yaml``:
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

from torchrl.data import Categorical

from torchrl_vg.collectors import VideoGuidedCollector
from torchrl_vg.data import HindsightReplayBuffer
from torchrl_vg.envs.objectnav import make_objectnav_envs, objectnav_scene
from torchrl_vg.evaluation import evaluate_tasks
from torchrl_vg.experiment import RunFolder, load_run_config
from torchrl_vg.experiment.components import make_loggers
from torchrl_vg.experiment.policy import make_policy
from torchrl_vg.experiment.video_models import make_video_model
from torchrl_vg.exploration import DiscreteChunkedRandomPolicy
from torchrl_vg.trainers import VideoGuidedTrainer

log = logging.getLogger("objectnav")
CONFIG = Path(__file__).resolve().parent.parent / "configs" / "objectnav.yaml"
WORDS = {w: f"{s}.{w}" for s, ws in (("run", ("preset", "seed", "out_dir", "device", "resume", "eval_only")), ("env", ("scene",))) for w in ws} | {"video": "video.model"}


def main(argv: list[str]) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    cfg = load_run_config(CONFIG, argv, shorthands=WORDS, resolve=objectnav_scene, task_key="scene")  # resume: its config.json under the words
    run, env, v, p, ex, b, tr, e = (cfg[k] for k in ("run", "env", "video", "policy", "explore", "buffer", "train", "eval"))
    folder = RunFolder.open(cfg)  # one run per out_dir: a new one needs an unused folder, resume=true its checkpoint
    out = folder.path
    log.info("preset %s, scene %s, video %s -> %s", run["preset"], env["scene"], v["model"], out.resolve())

    # 1. Task text -> env factory, one per target (random and video-guided episodes alike; eval with its own step limit).
    make_envs = make_objectnav_envs(env["scene"], image_size=env["image_size"], max_episode_steps=env["max_episode_steps"], sim_state=True,
                                    done_ends_episode=env["done_ends_episode"])
    eval_envs = make_objectnav_envs(env["scene"], image_size=env["image_size"], max_episode_steps=e["max_episode_steps"], sim_state=True,
                                    done_ends_episode=env["done_ends_episode"])
    # 2. The video model, frozen: the oracle, retrieval from the expert's demos, a model trained on their frames (cached) or a checkpoint.
    video_model = make_video_model(cfg, run["device"])
    # 3. The policy: actor, BC loss (cross-entropy on the first action of each relabelled slice), EMA, the acting policy.
    policy = make_policy(Categorical(4), image_size=env["image_size"], kind=p["kind"], preset=p["preset"], horizon=p["horizon"],
                         device=run["device"])
    # 4. One buffer for the targets (two pools), and the collector on the paper's schedule.
    buffer = HindsightReplayBuffer({"random": b["capacity"], "video": b["capacity"]}, horizon=p["horizon"], batch_size=tr["batch_size"],
                                   random_fraction=b["random_fraction"], max_episode_steps=env["max_episode_steps"], seed=run["seed"])
    collector = VideoGuidedCollector(
        make_envs, video_model, policy.env_policy, buffer, episode_steps=env["max_episode_steps"],
        n_random_init=ex["n_random_init"], n_random_extra=ex["n_random_extra"], random_every=ex["random_every"], video_every=ex["video_every"],
        random_policy=DiscreteChunkedRandomPolicy, random_policy_kwargs={"chunk_len": ex["chunk_len"], "probs": ex["probs"]},
        steps_per_subgoal=ex["steps_per_subgoal"], seed=run["seed"],
    )

    def evaluate_into(acting, where: Path) -> dict:
        return evaluate_tasks(acting, eval_envs, video_model, out_dir=where, n_episodes=e["n_episodes"], max_steps=e["max_episode_steps"],
                              steps_per_subgoal=e["steps_per_subgoal"], seed=e["seed"], n_videos=e["n_videos"], progress=False)

    def evaluate_fn(acting, iteration: int) -> dict:
        return evaluate_into(acting, out / "eval" / f"iter_{iteration:06d}")

    trainer = VideoGuidedTrainer(
        policy.loss, collector, buffer, policy.ema, env_policy=policy.env_policy, warm_start_steps=tr["warm_start_steps"],
        iterations=tr["iterations"], lr=tr["lr"], evaluate_fn=evaluate_fn, eval_every=tr["eval_every"], ckpt_every=tr["ckpt_every"],
        out_dir=out, loggers=make_loggers(cfg, out), log_every=tr["log_every"], time_budget_s=None if tr["minutes"] is None else 60 * tr["minutes"],
    )

    folder.resume(trainer)  # resume=true: the checkpoint's weights, buffer, schedule and RNG states (eval_only: no buffer)
    if run["eval_only"]:
        scores = evaluate_into(policy.env_policy, out / "eval_only" / f"iter_{trainer.iteration:06d}")
        collector.shutdown()
        log.info("eval only at iteration %d: %s", trainer.iteration, scores)
        return {"final": scores}

    # 5. Algorithm 1.
    trainer.bootstrap()                   # n_r random episodes per target
    for step in trainer.steps():
        metrics = trainer.collect()       # after the warm start: a video-guided episode per target every q_v, n_r' random every q_r
        metrics.update(trainer.update())  # cross-entropy on relabelled (x_t, a_t, x_t+h)
        trainer.finish_step(metrics)      # logs; evaluation every eval_every iterations

    # 6. Results: results.json (the last evaluation per target, exploration, buffer, history), eval/iter_*/task_*/.
    results = folder.finish(trainer)
    log.info("success per target: %s", {k: v for k, v in results["final"].items() if k != "iteration"})
    return results


if __name__ == "__main__":
    try:
        main(sys.argv[1:])
    except KeyboardInterrupt as stop:  # Ctrl-C or kill: once training runs, the trainer has checkpointed the step it stopped at
        log.warning("interrupted (%s); add resume=true to the same command to continue from its last checkpoint", stop or "before training")
        sys.exit(130)
