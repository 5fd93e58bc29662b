"""Every part of a run of Algorithm 1, built from its config's sections (``env``, ``video``, ``policy``, ``explore``,
``buffer``, ``train``, ``eval``, ``log``), each by the torchrl_vg component its section names.

=============  ====================================================================================
part           built by
=============  ====================================================================================
envs           :func:`~torchrl_vg.envs.make_metaworld_env` (or the ``make_envs`` given: LIBERO's scenes), task
               text -> factory for each episode kind: ``random`` (``env.max_episode_steps``), ``video`` (a
               whole plan) and ``eval``
video_model    :func:`~torchrl_vg.experiment.make_video_model` (frozen; fine-tuned on the run's successes with
               ``video.refine_every``: :func:`make_refiner`)
policy         :func:`~torchrl_vg.experiment.make_policy` (actor, loss, EMA, env policy)
buffer         :class:`~torchrl_vg.data.HindsightReplayBuffer` (a random and a video-guided pool)
collector      :class:`~torchrl_vg.collectors.VideoGuidedCollector` (the paper's schedule; its video-guided episodes
               through :class:`~torchrl_vg.exploration.GraspPrimitive` with ``explore.grasp_primitive``)
trainer        :class:`~torchrl_vg.trainers.VideoGuidedTrainer`, evaluating with
               :func:`~torchrl_vg.evaluation.evaluate_tasks` into ``eval/iter_<iteration>/``
=============  ====================================================================================
"""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torchrl.data import TensorSpec
from torchrl.envs import EnvBase

from torchrl_vg.acceleration import compile_networks, resolve_compile
from torchrl_vg.collectors import RayVideoGuidedCollector, VideoGuidedCollector, resolve_num_workers
from torchrl_vg.data import HindsightReplayBuffer
from torchrl_vg.envs import make_metaworld_env
from torchrl_vg.envs.metaworld import TASK_TEXTS
from torchrl_vg.evaluation import EvaluationWorkers, evaluate_tasks
from torchrl_vg.exploration import GraspPrimitive
from torchrl_vg.exploration.grasp_primitive import PROBES
from torchrl_vg.experiment.policy import Policy, make_policy
from torchrl_vg.experiment.demo_cache import demo_episodes
from torchrl_vg.experiment.video_models import make_video_model, trained_video_dir
from torchrl_vg.trainers import VideoGuidedTrainer
from torchrl_vg.video import VideoModel
from torchrl_vg.video.refine import VideoModelRefiner, trainable_video_model
from torchrl_vg.video.training import check_video_model

logger = logging.getLogger(__name__)

#: ``make_envs(mode, max_episode_steps)`` -> task text -> env factory, for each episode kind (``"random"``, ``"video"``,
#: ``"eval"``); several tasks make a multi-task run (one policy, one buffer)
EnvFactories = Callable[[str, int], dict[str, Callable[[], EnvBase]]]


@dataclass
class Experiment:
    """The parts of a run (see the module's table); :meth:`evaluate_into` scores a policy as the trainer's evaluations do.

    Examples:
        See :func:`make_experiment`.
    """

    cfg: dict[str, Any]
    task_text: str  # the first task's (the only one of a Meta-World run)
    envs: dict[str, dict[str, Callable[[], EnvBase]]]  # episode kind -> task text -> env factory
    video_model: VideoModel
    policy: Policy
    buffer: HindsightReplayBuffer
    collector: VideoGuidedCollector | RayVideoGuidedCollector
    trainer: VideoGuidedTrainer
    grasp: GraspPrimitive | None = None  # the grasp primitive around the acting policy (explore.grasp_primitive)
    eval_workers: EvaluationWorkers | None = None  # eval.num_workers > 1: started at the first evaluation, kept until shutdown

    def evaluate_into(self, policy, folder: str | Path) -> dict:
        """The ``eval`` section's evaluation of ``policy`` on fixed new layouts, its videos and ``eval.json`` in
        ``folder``: in this process for ``eval.num_workers`` 1; else on worker processes started at the first
        evaluation and kept for the next ones (:attr:`eval_workers`), or with ``eval.lockstep`` on envs stepped
        together with the policy here. See :func:`make_experiment`."""
        e = self.cfg["eval"]
        # (object navigation's config has neither key: one process)
        lockstep, count = bool(e.get("lockstep", False)), resolve_num_workers(e.get("num_workers", 1), e["n_episodes"], name="eval.num_workers")
        if count > 1 and not lockstep and self.eval_workers is None:
            self.eval_workers = EvaluationWorkers(self.envs["eval"], self.video_model, policy, count)
        return evaluate_tasks(policy, self.envs["eval"], self.video_model, n_episodes=e["n_episodes"],
                              max_steps=e["max_episode_steps"], seed=e["seed"], steps_per_subgoal=steps_per_subgoal(e["steps_per_subgoal"]),
                              n_videos=e["n_videos"], out_dir=folder, num_workers=count, workers=self.eval_workers, lockstep=lockstep)

    def shutdown(self) -> None:
        """Stops the collector's and the evaluation's worker processes (a script's exit stops them too)."""
        self.collector.shutdown()
        if self.eval_workers is not None:
            self.eval_workers.shutdown()
            self.eval_workers = None


def steps_per_subgoal(value) -> int | tuple[int, int]:
    """A config's env steps per plan frame: an int, or a ``[low, high]`` range (a tuple).

    Examples:
        >>> steps_per_subgoal([32, 48]), steps_per_subgoal(40)
        ((32, 48), 40)
    """
    return tuple(value) if isinstance(value, list) else value


def metaworld_env_factories(cfg: dict[str, Any]) -> EnvFactories:
    """The main example's envs: ``env.task`` of Meta-World, a factory per episode kind (the oracle plans in a copy of the
    simulator: then the envs give its state).

    Examples:
        >>> make = metaworld_env_factories({"env": {"task": "door-open-v3", "image_size": 32, "camera": "corner"}, "video": {"model": "oracle"}})
        >>> list(make("random", 120))
        ['open the door']
    """
    env, oracle = cfg["env"], cfg["video"]["model"] == "oracle"

    def make_envs(mode: str, max_episode_steps: int) -> dict[str, Callable[[], EnvBase]]:
        return {TASK_TEXTS[env["task"]]: functools.partial(make_metaworld_env, env["task"], image_size=env["image_size"], camera=env["camera"],
                                                           max_episode_steps=max_episode_steps, sim_state=oracle, state="full" if oracle else None)}

    return make_envs


def make_experiment(cfg: dict[str, Any], device: torch.device | str = "cpu", *, make_envs: EnvFactories | None = None,
                    action_spec: TensorSpec | None = None) -> Experiment:
    """Builds every part of a run from a checked config (:func:`~torchrl_vg.experiment.load_run_config`), seeded by
    ``run.seed``, in the order that fixes what a seed gives: envs, video model, policy, buffer, collector, trainer.
    The policy and a diffusion video model live on ``device``; the trainer writes to ``run.out_dir``. ``make_envs``
    gives another benchmark's envs (default :func:`metaworld_env_factories`), ``action_spec`` their action spec
    (default: read from a first env). ``explore.grasp_primitive`` (LIBERO; off when absent) runs the video-guided
    episodes through :class:`~torchrl_vg.exploration.GraspPrimitive`, and ``explore.low`` / ``explore.high`` bound the
    random chunks' means (absent: the action spec's bounds).

    Examples:
        >>> import tempfile, torchrl_vg
        >>> from torchrl_vg.experiment import load_run_config
        >>> config = Path(torchrl_vg.__file__).parents[1] / "configs" / "metaworld_door_open.yaml"  # the main example's
        >>> words = ["preset=smoke", "explore.n_random_init=1", "train.warm_start_steps=1", "train.iterations=2", "train.eval_every=2",
        ...          "eval.n_episodes=1", "eval.n_videos=0"]
        >>> with tempfile.TemporaryDirectory() as d:
        ...     x = make_experiment(load_run_config(config, [*words, f"out_dir={d}"]))
        ...     history = x.trainer.train()  # bootstrap, warm start, Algorithm 1, evaluations
        ...     x.collector.shutdown()
        >>> x.task_text, x.trainer.step, [h["iteration"] for h in history], type(x.policy.actor).__name__
        ('open the door', 3, [0, 2], 'ChunkedDiffusionActor')
    """
    run, env, ex, e, p = cfg["run"], cfg["env"], cfg["explore"], cfg["eval"], cfg["policy"]
    out, seed = Path(run["out_dir"]), run["seed"]
    resolve_num_workers(e["num_workers"], e["n_episodes"], name="eval.num_workers")  # a bad value named now, not at the first evaluation
    resolve_num_workers(ex["num_workers"], 1, name="explore.num_workers")
    if cfg["train"]["ckpt_every"] == 0:
        logger.warning("train.ckpt_every=0: no checkpoint is written but at a stop (Ctrl-C, kill), so a crash cannot be resumed and the "
                       "finished run cannot be scored again (eval_only=true); set train.ckpt_every=<updates> to keep them")
    torch.manual_seed(seed)
    # the envs of each episode kind: random episodes last env.max_episode_steps; video-guided and evaluation episodes
    # follow a whole plan, so they are longer
    make_envs = metaworld_env_factories(cfg) if make_envs is None else make_envs
    envs = {mode: make_envs(mode, steps)
            for mode, steps in (("random", env["max_episode_steps"]), ("video", ex["video_episode_steps"]), ("eval", e["max_episode_steps"]))}
    task_text = next(iter(envs["random"]))
    if action_spec is None:
        probe = envs["random"][task_text]()
        action_spec = probe.action_spec
        probe.close()

    tic = time.perf_counter()
    video_model = make_video_model(cfg, device)
    check_video_model(video_model, env["image_size"], name=f"video={cfg['video']['model']}",
                      text_fix="set video.text_encoder=<the folder of the CLIP text model it was trained with>")
    logger.info("video model ready (%.0f s): %s", time.perf_counter() - tic, type(video_model).__name__)

    policy = make_policy(action_spec, image_size=env["image_size"], device=device, **p)
    logger.info("policy: %s, %.1fM parameters, goal size %s, goal augmentation %s", p["kind"], sum(q.numel() for q in policy.actor.parameters()) / 1e6,
                p["goal_size"] or env["image_size"], policy.loss.goal_augment or "none")

    b, tr = cfg["buffer"], cfg["train"]
    if resolve_compile(tr["compile"], device):  # the trained networks only: the EMA copy that acts stays eager
        logger.info("train.compile: torch.compile of the policy's %s (the first updates compile: minutes on a CPU)",
                    ", ".join(compile_networks(policy.actor)))
    buffer = HindsightReplayBuffer(
        {"random": b["capacity"], "video": b["capacity"]}, horizon=p["horizon"], batch_size=tr["batch_size"], storage=b["storage"],
        path=out / "replay_memmap", random_fraction=b["random_fraction"],
        max_episode_steps={"random": env["max_episode_steps"], "video": ex["video_episode_steps"]}, seed=seed,
    )
    # explore.ray: the same schedule, its episodes run by Ray actors (ray_workers of them, on ray_address's cluster)
    collector_class, on_ray = VideoGuidedCollector, {"num_workers": ex["num_workers"]}
    if ex["ray"]:
        collector_class, on_ray = RayVideoGuidedCollector, {"num_workers": ex["ray_workers"], "address": ex["ray_address"]}
    # the release's grasp primitive in video-guided episodes (LIBERO: its envs then give the wrist camera's depth), with the
    # probe explore.grasp_probe names (configs written before it: the release's)
    acting, probe = policy.env_policy, ex.get("grasp_probe", "release")
    if probe not in PROBES:
        raise ValueError(f"explore.grasp_probe={probe!r} is unknown; use one of {sorted(PROBES)}")
    if ex.get("grasp_primitive"):
        acting = GraspPrimitive(policy.env_policy, check_every=p["n_action_steps"], **PROBES[probe])
    collector = collector_class(
        envs["random"], video_model, acting, buffer, make_video_envs=envs["video"], **on_ray,
        episode_steps=env["max_episode_steps"], video_episode_steps=ex["video_episode_steps"],
        n_random_init=ex["n_random_init"], n_random_extra=ex["n_random_extra"], random_every=ex["random_every"], video_every=ex["video_every"],
        random_policy_kwargs={"chunk_len": ex["chunk_len"], "sigma": ex["sigma"], "gripper_dims": tuple(ex["gripper_dims"]),
                              "low": ex.get("low"), "high": ex.get("high")},
        steps_per_subgoal=steps_per_subgoal(ex["steps_per_subgoal"]), seed=seed,
    )
    experiment = Experiment(cfg, task_text, envs, video_model, policy, buffer, collector, trainer=None,
                            grasp=acting if isinstance(acting, GraspPrimitive) else None)

    def evaluate_fn(acting, iteration: int) -> dict:
        return experiment.evaluate_into(acting, out / "eval" / f"iter_{iteration:06d}")

    experiment.trainer = VideoGuidedTrainer(
        policy.loss, collector, buffer, policy.ema, env_policy=policy.env_policy, warm_start_steps=tr["warm_start_steps"],
        iterations=tr["iterations"], lr=tr["lr"], grad_clip=tr["grad_clip"], evaluate_fn=evaluate_fn, eval_every=tr["eval_every"],
        eval_after_warm_start=tr["eval_after_warm_start"], ckpt_every=tr["ckpt_every"], out_dir=out, loggers=make_loggers(cfg, out), log_every=tr["log_every"],
        time_budget_s=None if tr["minutes"] is None else 60 * tr["minutes"], precision=tr["precision"],
        refiner=make_refiner(cfg, video_model),
    )
    return experiment


def make_refiner(cfg: dict[str, Any], video_model) -> VideoModelRefiner | None:
    """The ``video.refine_*`` keys' :class:`~torchrl_vg.video.refine.VideoModelRefiner` (``None`` when
    ``video.refine_every=0``): every ``refine_every`` video-guided episodes (once ``refine_min_episodes`` successes are
    kept), ``refine_steps`` steps at ``refine_lr`` on the last ``refine_max_episodes`` successes, mixed half and half
    with the model's own demos (``video=trained``: the demos it trained on; a checkpoint: the ``demos/`` beside it,
    when there) (``video.batch_size``, ``video.first_frame_prob``, ``run.seed``).

    Raises:
        ValueError: refinement asked of a video model that is not a diffusion model trained here or loaded from
            a checkpoint (the oracle, retrieval, a diffusers pipeline, a reference_plan model), or with Ray's
            collector (``explore.ray``: its actors keep the video model they started with).

    Examples:
        >>> v = {"model": "oracle", "refine_every": 0, "refine_steps": 100, "refine_max_episodes": 50, "refine_min_episodes": 5, "refine_lr": 3e-4}
        >>> make_refiner({"video": v}, None) is None
        True
        >>> from torchrl_vg.video import OracleVideoModel
        >>> try:
        ...     make_refiner({"video": v | {"refine_every": 5}}, OracleVideoModel(image_size=16))
        ... except ValueError as err:
        ...     print(str(err)[:60])
        video refinement fine-tunes a diffusion video model (AVDCVid
    """
    v = cfg["video"]
    if not v["refine_every"]:
        return None
    trainable_video_model(video_model)  # the one-line refusals before any demo is read
    if cfg.get("explore", {}).get("ray"):
        raise ValueError(f"video.refine_every={v['refine_every']} with explore.ray=true: Ray's actors plan with the video model they "
                         "started with, so the refined weights would not reach them; use explore.num_workers or video.refine_every=0")
    if str(v["model"]) == "trained":
        demos = demo_episodes(cfg, trained_video_dir(cfg) / "demos")
    else:  # a checkpoint: the demos recorded beside it (examples/train_video_model.py's run folder), if any
        beside = Path(str(v["model"])).parent / "demos"
        demos = demo_episodes(cfg, beside) if any(beside.glob("*.npz")) else None
    return VideoModelRefiner(video_model, every=v["refine_every"], steps=v["refine_steps"], max_episodes=v["refine_max_episodes"],
                             min_episodes=v["refine_min_episodes"], lr=v["refine_lr"], demos=demos, batch_size=v["batch_size"],
                             first_frame_prob=v["first_frame_prob"], seed=cfg["run"]["seed"])


def make_loggers(cfg: dict[str, Any], out: str | Path) -> list:
    """TorchRL loggers of the ``log`` section into ``out/logs``: CSV (no setup) and wandb (offline unless
    ``log.wandb_mode=online``; when wandb is missing or unusable, a warning and CSV alone).

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     [type(lg).__name__ for lg in make_loggers({"log": {"backends": ["csv"], "wandb_mode": "offline"}}, d)]
        ['CSVLogger']
    """
    from torchrl.record.loggers import CSVLogger

    loggers, name, out = [], "train", Path(out)
    for backend in cfg["log"]["backends"]:
        if backend == "csv":
            loggers.append(CSVLogger(name, log_dir=str(out / "logs")))
        elif backend == "wandb":
            try:
                from torchrl.record.loggers import WandbLogger

                loggers.append(WandbLogger(name, offline=cfg["log"]["wandb_mode"] != "online", save_dir=str(out / "logs"),
                                           project=cfg["log"]["wandb_project"], config=cfg))
            except Exception as err:  # noqa: BLE001 - wandb missing or unusable: CSV still logs everything
                logger.warning("wandb logging is off (%s: %s); the CSV logger keeps the scalars", type(err).__name__, err)
        else:
            raise ValueError(f"log.backends has {backend!r}; use csv and/or wandb")
    return loggers

