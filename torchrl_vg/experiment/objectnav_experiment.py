"""A run of Algorithm 1 on object navigation, built from ``configs/objectnav.yaml``'s sections: what
``examples/objectnav.py`` runs and what ``examples/compare.py env=objectnav`` reuses for our row.

It differs from :func:`~torchrl_vg.experiment.make_experiment` (the continuous-action benchmarks) in three parts:
random exploration draws uniform discrete actions (:class:`~torchrl_vg.exploration.DiscreteChunkedRandomPolicy`,
chunks of 1 as in the paper), the policy is the paper's single-action navigation MLP over a ``Categorical(4)``
action, and video-guided episodes last a random episode's 50 steps (a plan spans the whole episode).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import torch
from torchrl.data import Categorical

from torchrl_vg.collectors import VideoGuidedCollector
from torchrl_vg.data import HindsightReplayBuffer
from torchrl_vg.envs.objectnav import ACTION_NAMES, make_objectnav_envs
from torchrl_vg.experiment.components import Experiment, make_loggers
from torchrl_vg.experiment.policy import make_policy
from torchrl_vg.experiment.video_models import make_video_model
from torchrl_vg.exploration import DiscreteChunkedRandomPolicy
from torchrl_vg.trainers import VideoGuidedTrainer

logger = logging.getLogger(__name__)

#: ``examples/objectnav.py``'s command-line words (``scene=house`` for ``env.scene=house``, ``video=`` for ``video.model``)
OBJECTNAV_WORDS = {w: f"{s}.{w}" for s, ws in (("run", ("preset", "seed", "out_dir", "device", "resume", "eval_only")), ("env", ("scene",)))
                   for w in ws} | {"video": "video.model"}


def make_objectnav_experiment(cfg: dict[str, Any], device: torch.device | str = "cpu") -> Experiment:
    """Every part of an object-navigation run from its checked config (:func:`~torchrl_vg.experiment.load_run_config`
    with ``shorthands=OBJECTNAV_WORDS, resolve=objectnav_scene, task_key="scene"``): the scene's three targets as one
    multi-task run (one policy, one buffer), in the order of :func:`~torchrl_vg.experiment.make_experiment`.

    Examples:
        >>> import tempfile, torchrl_vg
        >>> from pathlib import Path
        >>> from torchrl_vg.envs.objectnav import objectnav_scene
        >>> from torchrl_vg.experiment import load_run_config
        >>> config = Path(torchrl_vg.__file__).parents[1] / "configs" / "objectnav.yaml"
        >>> with tempfile.TemporaryDirectory() as d:
        ...     cfg = load_run_config(config, ["preset=smoke", f"out_dir={d}"], shorthands=OBJECTNAV_WORDS, resolve=objectnav_scene, task_key="scene")
        ...     x = make_objectnav_experiment(cfg)  # x.trainer.train() would run it (tests/examples/test_objectnav.py)
        ...     x.shutdown()
        >>> sorted(x.envs["eval"]), x.policy.actor.discrete, {type(r).__name__ for r in x.collector.random_policies.values()}
        (['go to the medkit', 'go to the office chair', 'go to the red box'], True, {'DiscreteChunkedRandomPolicy'})
    """
    run, env, v, p, ex, b, tr, e = (cfg[k] for k in ("run", "env", "video", "policy", "explore", "buffer", "train", "eval"))
    out, seed = Path(run["out_dir"]), run["seed"]
    torch.manual_seed(seed)  # what a seed gives: the policy's initial weights, then the collector's own generators
    # 1. Task text -> env factory per target; random and video-guided episodes alike (a plan spans the episode), eval with its own limit.
    def make_envs(max_episode_steps: int) -> dict:
        return make_objectnav_envs(env["scene"], image_size=env["image_size"], max_episode_steps=max_episode_steps, sim_state=True,
                                   done_ends_episode=env["done_ends_episode"])

    train_envs = make_envs(env["max_episode_steps"])
    envs = {"random": train_envs, "video": train_envs, "eval": make_envs(e["max_episode_steps"])}
    # 2. The video model, frozen: the oracle, retrieval from the expert's demos, a model trained on their frames (cached) or a checkpoint.
    video_model = make_video_model(cfg, device)
    # 3. The policy: actor, BC loss (cross-entropy on the first action of each relabelled slice), EMA, the acting policy.
    policy = make_policy(Categorical(len(ACTION_NAMES)), image_size=env["image_size"], kind=p["kind"], preset=p["preset"], horizon=p["horizon"],
                         device=device)
    # 4. One buffer for the targets (two pools), and the collector on the paper's schedule.
    buffer = HindsightReplayBuffer({"random": b["capacity"], "video": b["capacity"]}, horizon=p["horizon"], batch_size=tr["batch_size"],
                                   random_fraction=b["random_fraction"], max_episode_steps=env["max_episode_steps"], seed=seed)
    collector = VideoGuidedCollector(
        train_envs, video_model, policy.env_policy, buffer, episode_steps=env["max_episode_steps"],
        n_random_init=ex["n_random_init"], n_random_extra=ex["n_random_extra"], random_every=ex["random_every"], video_every=ex["video_every"],
        random_policy=DiscreteChunkedRandomPolicy, random_policy_kwargs={"chunk_len": ex["chunk_len"], "probs": ex["probs"]},
        steps_per_subgoal=ex["steps_per_subgoal"], seed=seed,
    )
    experiment = Experiment(cfg, next(iter(train_envs)), envs, video_model, policy, buffer, collector, trainer=None)

    def evaluate_fn(acting, iteration: int) -> dict:  # every target, 25 episodes each, into eval/iter_<iteration>/task_<i>/
        return experiment.evaluate_into(acting, out / "eval" / f"iter_{iteration:06d}")

    # 5. Algorithm 1's trainer: bootstrap, warm start, collect / update / evaluate.
    experiment.trainer = VideoGuidedTrainer(
        policy.loss, collector, buffer, policy.ema, env_policy=policy.env_policy, warm_start_steps=tr["warm_start_steps"],
        iterations=tr["iterations"], lr=tr["lr"], evaluate_fn=evaluate_fn, eval_every=tr["eval_every"], ckpt_every=tr["ckpt_every"],
        out_dir=out, loggers=make_loggers(cfg, out), log_every=tr["log_every"],
        time_budget_s=None if tr["minutes"] is None else 60 * tr["minutes"],
    )
    return experiment
