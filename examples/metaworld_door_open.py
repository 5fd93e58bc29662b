"""Video-guided exploration on Meta-World door-open, end to end (Algorithm 1 of Luo & Du, 2025).

    python examples/metaworld_door_open.py                       # the whole method, default preset
    python examples/metaworld_door_open.py preset=small video=oracle task=handle-press-v3 out_dir=runs/x
    python examples/metaworld_door_open.py out_dir=runs/x resume=true      # continue a killed run (its config.json)
    python examples/metaworld_door_open.py out_dir=runs/x eval_only=true video=<checkpoint.pt>   # score it with other plans

Top to bottom, every part a torchrl_vg component:
  1. the pixel env (make_metaworld_env), one per task text;
  2. the video model: trained here from action-free demos (cached for the next run), loaded from a
     checkpoint, AVDC's released one, the oracle (the scripted expert in a copy of the simulator), or
     retrieval from the demos (``video=nearest``: the nearest demo frame's continuation, no training),
     or a diffusion model editing that retrieved plan (``video.edit=<strength>``);
  3. the goal-conditioned chunked diffusion policy, its EMA and its denoising loss;
  4. the replay buffer of whole episodes with hindsight relabelling, and the collector that
     alternates random-chunk exploration and video-guided rollouts on the paper's schedule;
  5. the trainer: bootstrap, warm start, Algorithm 1, evaluations, checkpoints;
  6. the final evaluation: success rate, videos (plan | rollout), the success curve.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import shutil
import sys
import time
from pathlib import Path

import torch

import torchrl_vg  # noqa: F401  (headless rendering before mujoco loads)
from torchrl_vg.collectors import VideoGuidedCollector
from torchrl_vg.config import load_experiment_config
from torchrl_vg.data import HindsightReplayBuffer, load_expert_episodes, record_expert_episodes
from torchrl_vg.envs import make_metaworld_env, resolve_task
from torchrl_vg.evaluation import evaluate_tasks
from torchrl_vg.modules import PRESETS, ChunkedDiffusionActor, GoalAugmentation, GoalConditionedMLPActor, PolicyEMA
from torchrl_vg.modules.goal_augmentation import parse_goal_augment
from torchrl_vg.objectives import ChunkedDiffusionLoss, GoalConditionedBCLoss
from torchrl_vg.trainers import RunLock, VideoGuidedTrainer, checkpoint_folder
from torchrl_vg.video import AVDCVideoModel, NearestDemoVideoModel, OracleVideoModel, RetrievalEditVideoModel
from torchrl_vg.video.avdc_video_model import preset_config
from torchrl_vg.video.resized import ResizedVideoModel, resize_frames
from torchrl_vg.video.text import make_text_encoder
from torchrl_vg.acceleration import resolve_compile, resolve_device
from torchrl_vg.video.training import check_video_model, load_video_model, train_video_model

log = logging.getLogger("metaworld_door_open")
CONFIG = Path(__file__).resolve().parent.parent / "configs" / "metaworld_door_open.yaml"
# what a checkpoint's weights were built for: a resumed or re-scored run refuses words that change them
FIXED_ON_RESUME = ("env.image_size", "env.camera", "policy.kind", "policy.preset", "policy.horizon", "policy.goal_size")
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


def demo_episodes(cfg: dict, demo_dir: Path) -> list:
    """The task's action-free demos in ``demo_dir``, recorded there first when it has none."""
    env, d = cfg["env"], cfg["demos"]
    if any(demo_dir.glob("*.npz")):
        episodes = load_expert_episodes(demo_dir, task=env["task"]).episodes
        if len(episodes) < d["n_episodes"]:
            log.warning("demos.n_episodes=%d but %s holds %d of %s: using those (delete the folder to record %d)",
                        d["n_episodes"], demo_dir, len(episodes), env["task"], d["n_episodes"])
        return episodes
    log.info("recording %d action-free expert demos in %s (about %.0f s)", d["n_episodes"], demo_dir, 1.5 * d["n_episodes"])
    partial = demo_dir.with_name(demo_dir.name + ".partial")  # renamed when complete: a killed recording is not reused
    shutil.rmtree(partial, ignore_errors=True)
    episodes = record_expert_episodes(
        env["task"], d["n_episodes"], image_size=env["image_size"], camera=env["camera"],
        seed=cfg["run"]["seed"], max_episode_steps=d["max_episode_steps"], out_dir=partial,
    ).episodes
    if demo_dir.exists() and any(demo_dir.iterdir()):  # a folder with other files: move the demos in
        for file in sorted(partial.iterdir()):
            file.rename(demo_dir / file.name)
        partial.rmdir()
    else:
        shutil.rmtree(demo_dir, ignore_errors=True)
        partial.rename(demo_dir)
    return episodes


def own_size(cfg: dict) -> int | None:
    """``video.model_size`` when the video model plans at a size of its own (not the env's), else ``None``."""
    size = cfg["video"]["model_size"]
    return None if size in (None, cfg["env"]["image_size"]) else size


def trained_video_dir(cfg: dict) -> Path:
    """The cache folder of the video model ``video=trained`` trains (its options are in the name)."""
    v, env = cfg["video"], cfg["env"]
    options = (f"{'_residual' * bool(v['residual'])}{'_x0' * (v['prediction_type'] == 'sample')}{'_ref' * bool(v['reference_plan'])}"
               f"{'_first%g' % v['first_frame_prob'] if v['first_frame_prob'] else ''}{'_clip' * (v['text_encoder'] != 'minilm')}")
    at = f"_at{own_size(cfg)}" if own_size(cfg) else ""  # trained at its own size
    return Path(v["cache_dir"]) / f"{env['task']}_{v['preset']}{options}_{env['image_size']}px{at}_{v['minutes']}min"


def nearest_demo_dir(cfg: dict) -> Path:
    """Where ``video=nearest`` and ``video.edit`` find (or first record) their demos: ``nearest:<dir>``,
    else ``video.edit_demos``, else the demos a trained model was trained on, else the task's cache."""
    v, env = cfg["video"], cfg["env"]
    choice = str(v["model"])
    if choice.startswith("nearest:"):
        return Path(choice.removeprefix("nearest:"))
    if v["edit_demos"]:
        return Path(v["edit_demos"])
    if choice not in ("nearest", "oracle"):
        own = trained_video_dir(cfg) / "demos" if choice == "trained" else Path(choice.removeprefix("avdc:")).parent / "demos"
        if any(own.glob("*.npz")):
            return own
    return Path(v["cache_dir"]) / f"{env['task']}_demos_{env['image_size']}px"


def make_video_model(cfg: dict, out: Path, device: torch.device | str = "cpu"):
    """The video model the config asks for (``video.model``), editing retrieved plans when ``video.edit`` is set;
    a diffusion model is trained (when it is trained here) and samples on ``device``."""
    size, env_size = own_size(cfg), cfg["env"]["image_size"]
    if size and (cfg["video"]["edit"] is not None or cfg["video"]["reference_plan"]):  # before any training
        raise ValueError(f"video.model_size={size} plans at its own size, which video.edit and reference_plan models do not: "
                         "add video.model_size=null for them")
    model, strength = make_base_video_model(cfg, out, device), cfg["video"]["edit"]
    if strength is None and getattr(model, "reference_plan", False):
        strength = 1.0  # a model trained beside retrieved plans plans from one: sample from noise beside it
    if size and isinstance(model, AVDCVideoModel):
        if strength is not None:
            raise ValueError(f"video.model_size={size} plans at its own size, which a reference_plan checkpoint does not: "
                             "add video.model_size=null for it")
        if model.image_size != (size, size):
            raise ValueError(f"video.model_size={size} but the video model plans {model.image_size} frames: give video.model_size={model.image_size[0]}")
        log.info("video model: planning at %dx%d, plans resized to %dx%d", size, size, env_size, env_size)
        return ResizedVideoModel(model, env_size)
    if strength is None:
        return model
    if not isinstance(model, AVDCVideoModel):
        raise ValueError(
            f"video.edit={strength} edits retrieved plans with a diffusion video model, but video.model={cfg['video']['model']!r} "
            "is not one: use trained, a checkpoint or avdc:<model-24.pt>, or leave video.edit=null"
        )
    retrieval = NearestDemoVideoModel(demo_episodes(cfg, nearest_demo_dir(cfg)), num_frames=model.num_frames)
    if model.reference_plan and strength == 1.0:
        log.info("video model: sampling beside the nearest demo's plan (a reference_plan model, %d DDIM steps)", model.num_inference_steps)
    else:
        log.info("video model: editing the nearest demo's plan (strength %g: %d of its %d DDIM steps)", strength,
                 max(1, round(model.num_inference_steps * strength)), model.num_inference_steps)
    return RetrievalEditVideoModel(model, retrieval, strength=strength)


def make_base_video_model(cfg: dict, out: Path, device: torch.device | str = "cpu"):
    """The video model of ``video.model``: trained here (cached), a checkpoint, AVDC's, the oracle or retrieval
    (the diffusion models on ``device``)."""
    v, env = cfg["video"], cfg["env"]
    choice = str(v["model"])
    if choice == "oracle":
        return OracleVideoModel(image_size=env["image_size"], camera=env["camera"])
    if choice == "nearest" or choice.startswith("nearest:"):  # retrieval from action-free demos: no training
        return NearestDemoVideoModel(demo_episodes(cfg, nearest_demo_dir(cfg)))
    text = make_text_encoder(v["text_encoder"])
    steps = dict(num_inference_steps=v["num_inference_steps"], precision=v["precision"])
    if choice.startswith("avdc:"):
        if text is None:
            raise ValueError(f"video={choice} reads CLIP ViT-B/32 text embeddings: set video.text_encoder=<a folder with "
                             "openai/clip-vit-base-patch32 saved by save_pretrained> (nothing is downloaded)")
        return AVDCVideoModel.from_avdc_checkpoint(choice.removeprefix("avdc:"), text_encoder=text, **steps).to(device)
    if choice != "trained":
        return load_video_model(choice, text_encoder=text, **steps).to(device)
    cached = trained_video_dir(cfg)
    done = cached / "trained.json"  # written when the training has used its whole budget
    options = {k: v[k] for k in ("preset", "residual", "prediction_type", "reference_plan", "first_frame_prob", "minutes", "batch_size",
                                 "lr", "text_encoder")} | {"image_size": env["image_size"]}
    if own_size(cfg):  # only then: older trained.json files have no such key
        options["model_size"] = own_size(cfg)
    if not done.exists() and (cached / "video_model.pt").exists() and "train_seconds" not in _checkpoint_keys(cached / "video_model.pt"):
        log.info("video model: %s predates trained.json (its options are in the folder's name): taken as finished", cached)
        done.write_text(json.dumps(options, indent=2))
    if done.exists():
        trained = json.loads(done.read_text())
        changed = sorted(k for k in options if trained.get(k) != options[k])
        if changed:
            # the words that reuse it (image_size is in the folder's name, so it is never among them; a key an older
            # trained.json lacks has no value to give)
            keep = " ".join(f"video.{k}={trained[k]}" for k in changed if k in trained)
            raise ValueError(f"{cached} holds a video model trained with other {', '.join(f'{k}={trained.get(k)!r}' for k in changed)}: "
                             f"{f'pass {keep} to use it, ' if keep else ''}delete the folder to train one with these, "
                             "or set video.cache_dir=<another folder>")
        log.info("video model: reusing %s", cached / "video_model.pt")
        return load_video_model(cached / "video_model.pt", text_encoder=text, **steps).to(device)
    demos = demo_episodes(cfg, cached / "demos")
    size = own_size(cfg) or env["image_size"]
    if own_size(cfg):  # the demos stay at the env's size on disk (retrieval reads them); the model trains on copies
        demos = [dataclasses.replace(ep, frames=resize_frames(ep.frames, size)) for ep in demos]
    # the preset's UNet with the text encoder's width: MiniLM's 384 (the default) or CLIP's
    model = AVDCVideoModel(preset_config(v["preset"], text), image_size=size, residual=v["residual"], prediction_type=v["prediction_type"],
                           reference_plan=v["reference_plan"], text_encoder=text, **steps)
    if (cached / "video_model.pt").exists():
        log.info("video model: %s was not finished (killed?): training it on to its %s min", cached / "video_model.pt", v["minutes"])
    log.info("training the %s video model on %d demos for up to %s min (cached in %s)", v["preset"], len(demos), v["minutes"], cached)
    try:
        train_video_model(
            model, demos, steps=10**9, out_dir=cached, batch_size=v["batch_size"], lr=v["lr"], resume=True,
            max_total_seconds=60 * v["minutes"], sample_every=250, ckpt_every=500, seed=cfg["run"]["seed"],
            first_frame_prob=v["first_frame_prob"], compile=resolve_compile(v["compile"], device), device=device,
        )
    except ValueError as err:
        if "cannot resume" not in str(err):
            raise
        raise ValueError(f"{cached / 'video_model.pt'} is an unfinished video model of another architecture: delete the folder "
                         "or set video.cache_dir=<another folder>") from err
    done.write_text(json.dumps(options, indent=2))
    return load_video_model(cached / "video_model.pt", text_encoder=text, **steps).to(device)


def _checkpoint_keys(file: Path) -> set[str]:
    """The keys of a cached video model checkpoint; a corrupt one is named with the fix."""
    try:
        return set(torch.load(file, map_location="cpu", weights_only=True))
    except Exception as err:  # noqa: BLE001
        raise ValueError(f"{file} cannot be read ({type(err).__name__}: {err}): delete its folder to train the video model again") from err


def make_loggers(cfg: dict, out: Path) -> list:
    """TorchRL loggers: CSV (no setup) and wandb (offline unless ``log.wandb_mode=online``)."""
    from torchrl.record.loggers import CSVLogger

    loggers, name = [], "train"
    for backend in cfg["log"]["backends"]:
        if backend == "csv":
            loggers.append(CSVLogger(name, log_dir=str(out / "logs")))
        elif backend == "wandb":
            try:
                from torchrl.record.loggers import WandbLogger

                loggers.append(WandbLogger(name, offline=cfg["log"]["wandb_mode"] != "online", save_dir=str(out / "logs"),
                                           project=cfg["log"]["wandb_project"], config=cfg))
            except Exception as err:  # noqa: BLE001 - wandb missing or unusable: CSV still logs everything
                log.warning("wandb logging is off (%s: %s); the CSV logger keeps the scalars", type(err).__name__, err)
        else:
            raise ValueError(f"log.backends has {backend!r}; use csv and/or wandb")
    return loggers


def save_config(cfg: dict, path: Path) -> None:
    """Writes the run's config.json, without the one-call words (resume, eval_only) that a later call gives again."""
    path.write_text(json.dumps({**cfg, "run": {**cfg["run"], "resume": False, "eval_only": False}}, indent=2))


def _budget(value) -> int | tuple[int, int]:
    """A config's steps per plan frame: an int or a [low, high] range."""
    return tuple(value) if isinstance(value, list) else value


def main(argv: list[str]) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    choose = lambda: "paper" if torch.cuda.is_available() else "small"  # noqa: E731
    cfg = load_experiment_config(CONFIG, argv, shorthands=SHORTHANDS, choose_preset=choose)
    saved = Path(cfg["run"]["out_dir"]) / "config.json"
    own = json.loads(saved.read_text()) if (cfg["run"]["resume"] or cfg["run"]["eval_only"]) and saved.is_file() else None
    if own is not None:
        # a resumed or re-scored run keeps the config it was started with; this command line's words go on top
        cfg = load_experiment_config(CONFIG, argv, shorthands=SHORTHANDS, choose_preset=choose, saved=own, fixed=FIXED_ON_RESUME)
    run, env_cfg, ex, tr = cfg["run"], cfg["env"], cfg["explore"], cfg["train"]
    out, seed = Path(run["out_dir"]), run["seed"]
    try:
        env_cfg["task"] = resolve_task(env_cfg["task"])  # one name (door-open-v3) for the caches and the demos' files
    except ValueError:
        raise ValueError(f"task={env_cfg['task']!r} is not a Meta-World v3 task; e.g. door-open-v3, handle-press-v3") from None
    if own is not None and env_cfg["task"] != resolve_task(own["env"]["task"]):  # compared once both names are resolved (door-open = door-open-v3)
        raise ValueError(f"task={env_cfg['task']} differs from the run's own {own['env']['task']} (in its config.json); drop the word or use another out_dir")
    choice = str(cfg["video"]["model"])
    if choice not in ("trained", "oracle", "nearest") and not choice.startswith(("nearest:", "avdc:")) and not Path(choice).is_file():
        raise ValueError(f"video={choice!r} is neither a choice nor a file: use trained | oracle | nearest[:<demo dir>] | "
                         "avdc:<model-24.pt> | <a checkpoint of examples/train_video_model.py>")
    if cfg["policy"]["preset"] not in PRESETS:
        raise ValueError(f"policy.preset={cfg['policy']['preset']!r} is unknown; use one of {sorted(PRESETS)}")
    if cfg["log"]["wandb_mode"] not in ("offline", "online"):
        raise ValueError(f"log.wandb_mode={cfg['log']['wandb_mode']!r} must be offline or online (drop wandb from log.backends to turn it off)")
    device = resolve_device(run["device"])
    # one training run per folder (a lock file the OS frees when its process ends, however it ends); eval_only only reads
    lock = None if run["eval_only"] else RunLock(out).acquire()
    # checked before any long phase: a run to continue needs its checkpoint, a new one an unused folder
    has_checkpoint = checkpoint_folder(out) is not None
    again = "eval_only=true" if run["eval_only"] else "resume=true" if run["resume"] else None
    if again and not has_checkpoint:
        raise FileNotFoundError(f"{again}: out_dir={out} has no checkpoint (checkpoints/trainer.pt); drop {again} to start a run there")
    if again and not saved.is_file():
        log.warning("%s: %s is missing, so this command line's config is used as it is", again, saved)
    if not again and has_checkpoint:
        raise FileExistsError(f"out_dir={out} already holds a run: add resume=true to continue it, eval_only=true to score it, "
                              "or give another out_dir")
    out.mkdir(parents=True, exist_ok=True)
    if not again:  # a resumed run's config.json is rewritten once its checkpoint has loaded; eval_only keeps the run's own
        save_config(cfg, saved)
    log.info("preset %s, ablation %s, video %s, task %s, device %s -> %s", run["preset"], run["ablation"], cfg["video"]["model"], env_cfg["task"], device, out.resolve())
    torch.manual_seed(seed)

    # 1. The env of each task (a dict: the collector is multi-task), keyed by the text the video model reads.
    oracle = cfg["video"]["model"] == "oracle"
    # Random episodes last env.max_episode_steps; video-guided and evaluation episodes follow a whole plan, so they are longer.
    e = cfg["eval"]
    env_of = {
        mode: functools.partial(make_metaworld_env, env_cfg["task"], image_size=env_cfg["image_size"], camera=env_cfg["camera"],
                                max_episode_steps=steps, sim_state=oracle, state="full" if oracle else None)
        for mode, steps in (("random", env_cfg["max_episode_steps"]), ("video", ex["video_episode_steps"]), ("eval", e["max_episode_steps"]))
    }
    probe = env_of["random"]()
    task_text, action_spec = probe.task_text, probe.action_spec
    probe.close()
    make_envs = {task_text: env_of["random"]}

    # 2. The video model (frozen from here on).
    tic = time.perf_counter()
    video_model = make_video_model(cfg, out, device)
    check_video_model(video_model, env_cfg["image_size"], name=f"video={cfg['video']['model']}",
                      text_fix="set video.text_encoder=<the folder of the CLIP text model it was trained with>")
    log.info("video model ready (%.0f s): %s", time.perf_counter() - tic, type(video_model).__name__)

    # 3. The policy, its EMA (acts in envs) and its loss.
    p = cfg["policy"]
    goal_augment = GoalAugmentation(p["goal_augment"], p=p["goal_augment_p"]) if parse_goal_augment(p["goal_augment"]) else None
    if p["kind"] == "diffusion":
        actor = ChunkedDiffusionActor(action_spec, image_size=env_cfg["image_size"], horizon=p["horizon"], n_action_steps=p["n_action_steps"],
                                      preset=p["preset"], num_inference_steps=p["num_inference_steps"], goal_size=p["goal_size"]).to(device)
        loss_module = ChunkedDiffusionLoss(actor, goal_augment=goal_augment)
        ema = PolicyEMA(actor)
        env_policy = ema.module.as_multistep()
    elif p["kind"] == "mlp":
        actor = GoalConditionedMLPActor(action_spec, image_size=env_cfg["image_size"], encoder="small" if p["preset"] == "small" else "resnet18").to(device)
        if p["goal_size"] is not None:
            raise ValueError(f"policy.goal_size={p['goal_size']} is an option of the diffusion actor: use policy.kind=diffusion or goal_size=null")
        loss_module = GoalConditionedBCLoss(actor, goal_augment=goal_augment)
        ema = PolicyEMA(actor)
        env_policy = ema.module
    else:
        raise ValueError(f"policy.kind={p['kind']!r} must be 'diffusion' or 'mlp'")
    log.info("policy: %s, %.1fM parameters, goal size %s, goal augmentation %s", p["kind"], sum(q.numel() for q in actor.parameters()) / 1e6,
             p["goal_size"] or env_cfg["image_size"], goal_augment or "none")

    # 4. Replay (whole episodes, relabelled slices) and the collector on the paper's schedule.
    b = cfg["buffer"]
    buffer = HindsightReplayBuffer(
        {"random": b["capacity"], "video": b["capacity"]}, horizon=p["horizon"], batch_size=tr["batch_size"], storage=b["storage"],
        path=out / "replay_memmap", random_fraction=b["random_fraction"],
        max_episode_steps={"random": env_cfg["max_episode_steps"], "video": ex["video_episode_steps"]}, seed=seed,
    )
    collector = VideoGuidedCollector(
        make_envs, video_model, env_policy, buffer, make_video_envs={task_text: env_of["video"]},
        episode_steps=env_cfg["max_episode_steps"], video_episode_steps=ex["video_episode_steps"],
        n_random_init=ex["n_random_init"], n_random_extra=ex["n_random_extra"], random_every=ex["random_every"], video_every=ex["video_every"],
        random_policy_kwargs={"chunk_len": ex["chunk_len"], "sigma": ex["sigma"], "gripper_dims": tuple(ex["gripper_dims"])},
        steps_per_subgoal=_budget(ex["steps_per_subgoal"]), seed=seed,
    )

    # 5. Algorithm 1.
    def evaluate_into(policy, folder: Path) -> dict:
        return evaluate_tasks(policy, {task_text: env_of["eval"]}, video_model, n_episodes=e["n_episodes"], max_steps=e["max_episode_steps"],
                              seed=e["seed"], steps_per_subgoal=_budget(e["steps_per_subgoal"]), n_videos=e["n_videos"], out_dir=folder)

    def evaluate_fn(policy, iteration: int) -> dict:
        return evaluate_into(policy, out / "eval" / f"iter_{iteration:06d}")
    trainer = VideoGuidedTrainer(
        loss_module, collector, buffer, ema, env_policy=env_policy, warm_start_steps=tr["warm_start_steps"], iterations=tr["iterations"],
        lr=tr["lr"], grad_clip=tr["grad_clip"], evaluate_fn=evaluate_fn, eval_every=tr["eval_every"], ckpt_every=tr["ckpt_every"],
        out_dir=out, loggers=make_loggers(cfg, out), log_every=tr["log_every"],
        time_budget_s=None if tr["minutes"] is None else 60 * tr["minutes"], precision=tr["precision"],
    )
    if again:
        trainer.load_checkpoint(replay=not run["eval_only"])  # evaluating needs no replay buffer (gigabytes for paper)
    if again == "resume=true":  # loaded: the config it goes on with
        save_config(cfg, saved)
    if run["eval_only"]:  # score the checkpoint with this command line's eval section, e.g. another protocol or seed
        # the plans' source is part of the name: one checkpoint can be scored with the oracle, then with a trained video model
        choice = str(cfg["video"]["model"])
        if choice in ("oracle", "trained", "nearest"):
            source = choice
        elif choice.startswith("nearest:"):
            source = f"nearest-{Path(choice.removeprefix('nearest:')).name}"
        else:  # a checkpoint: its folder (and its name when not the default)
            file = Path(choice.removeprefix("avdc:"))
            source = "-".join(n for n in (file.parent.name, "" if file.stem == "video_model" else file.stem) if n) or "model"
        source += "" if cfg["video"]["edit"] is None else f"_edit{cfg['video']['edit']:g}"
        budget = "-".join(map(str, e["steps_per_subgoal"])) if isinstance(e["steps_per_subgoal"], list) else e["steps_per_subgoal"]
        folder = out / "eval_only" / f"iter_{trainer.iteration:06d}_{budget}x{e['max_episode_steps']}_{e['n_episodes']}ep_seed{e['seed']}_{source}"
        shutil.rmtree(folder, ignore_errors=True)  # the same evaluation again: no videos left from the last one
        trainer.actor.eval()
        result = evaluate_into(trainer.env_policy(), folder)
        collector.shutdown()
        summary = {"iteration": trainer.iteration, "step": trainer.step, "video": choice, "eval": e, "result": result,
                   "exploration": collector.summary()}  # the run's own exploration, from its checkpoint
        (folder / "eval_only.json").write_text(json.dumps(summary, indent=2))
        log.info("eval only at iteration %d: success %.0f%%; results: %s", trainer.iteration, 100 * result["success_rate"], folder.resolve())
        return summary
    n_frames = ex["n_random_init"] * env_cfg["max_episode_steps"]
    log.info(
        "phases: %d random episodes (%d frames), %d warm-start updates, %d iterations with a video-guided episode every %s and "
        "%d random ones every %s; evaluation every %d iterations (%d episodes)",
        ex["n_random_init"], n_frames, tr["warm_start_steps"], tr["iterations"], ex["video_every"] or "never",
        ex["n_random_extra"], ex["random_every"], tr["eval_every"], e["n_episodes"],
    )
    history = trainer.train()
    collector.shutdown()
    lock.release()

    # 6. Results.
    final = history[-1] if history else {}
    summary = {"final": final, "exploration": collector.summary(), "buffer": buffer.stats(), "history": history}
    (out / "results.json").write_text(json.dumps(summary, indent=2, default=str))
    log.info("final success rate %s", f"{100 * final['success_rate']:.0f}%" if final else "n/a (no evaluation)")
    log.info("results: %s; curve: %s; videos: %s; checkpoints: %s", (out / "results.json").resolve(), (out / "success_curve.png").resolve(),
             (out / "eval").resolve(), trainer.checkpoint_dir.resolve())
    return summary


if __name__ == "__main__":
    try:
        main(sys.argv[1:])
    except KeyboardInterrupt as stop:  # Ctrl-C or kill: the trainer has checkpointed the step it stopped at
        log.warning("interrupted (%s); add resume=true to the same command to continue", stop or "before training")
        sys.exit(130)
