"""The video model a run's config asks for (``video.*``), and the cache of the ones trained here.

``video.model`` is ``trained`` (an AVDC-style diffusion model trained on the task's action-free demos,
kept in ``video.cache_dir`` under a folder named after its options and reused by later runs), a
checkpoint, ``avdc:<model-24.pt>`` (AVDC's release), ``diffusers:<folder>`` (any diffusers image-to-video
pipeline saved there by ``save_pretrained``, :class:`~torchrl_vg.video.DiffusersVideoModel`; ``video.model_size``
sets its size), ``oracle`` (the scripted expert) or ``nearest[:<demo dir>]`` (retrieval from demos). ``video.edit`` / ``reference_plan`` models edit the
retrieved plan; ``video.model_size`` plans at a size of its own (:class:`~torchrl_vg.video.ResizedVideoModel`).
A trained model's folder holds ``trained.json`` (its options) once its budget is used: a later run
with other options is refused, naming the words that reuse it; an unfinished one trains on.
``video.kind=susie`` makes ``trained`` a SuSIE-style :class:`~torchrl_vg.video.SubgoalImageModel` (one subgoal
image ``video.subgoal_steps`` env steps ahead at a time, the paper's "Ours w/ SuSIE"), cached the same way;
a checkpoint of one is recognised as such. ``video.closed_loop`` makes any of these models plan each new
subgoal from the current observation (:class:`~torchrl_vg.envs.transforms.VideoSubgoalTransform`'s
``replan_each_subgoal``).
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path
from typing import Any

import torch

from torchrl_vg.acceleration import resolve_autocast_dtype, resolve_compile
from torchrl_vg.data.kitchen_expert import KitchenOracle
from torchrl_vg.data.libero_expert import LiberoOracle
from torchrl_vg.experiment.demo_cache import demo_episodes, libero_demo_source
from torchrl_vg.video import AVDCVideoModel, ConsensusVideoModel, DiffusersVideoModel, NearestDemoVideoModel, OracleVideoModel, RetrievalEditVideoModel
from torchrl_vg.video.avdc_video_model import preset_config
from torchrl_vg.video.resized import ResizedVideoModel, resize_frames
from torchrl_vg.video.subgoal_image_model import (CHECKPOINT as SUBGOAL_CHECKPOINT, SubgoalImageModel, is_subgoal_image_checkpoint,
                                                  load_subgoal_image_model, train_subgoal_image_model)
from torchrl_vg.video.text import make_text_encoder
from torchrl_vg.video_model import video_module
from torchrl_vg.video.training import load_video_model, train_video_model

#: what ``video=trained`` trains (``video.kind``)
VIDEO_KINDS = ("video", "susie")

logger = logging.getLogger(__name__)


def own_size(cfg: dict[str, Any]) -> int | None:
    """``video.model_size`` when the video model plans at a size of its own (not the env's), else ``None``.

    Examples:
        >>> own_size({"video": {"model_size": 32}, "env": {"image_size": 64}}), own_size({"video": {"model_size": 64}, "env": {"image_size": 64}})
        (32, None)
    """
    size = cfg["video"]["model_size"]
    return None if size in (None, cfg["env"]["image_size"]) else size


def trained_video_dir(cfg: dict[str, Any]) -> Path:
    """The cache folder of the video model ``video=trained`` trains (its options are in the name; a
    ``video.kind=susie`` model's starts with ``susie`` and its ``subgoal_steps``).

    Examples:
        >>> v = {"cache_dir": "runs/video_models", "preset": "small_p2", "residual": True, "prediction_type": "sample",
        ...      "reference_plan": False, "first_frame_prob": 0.5, "text_encoder": "minilm", "minutes": 60, "model_size": 32}
        >>> trained_video_dir({"video": v, "env": {"task": "door-open-v3", "image_size": 64}}).as_posix()
        'runs/video_models/door-open-v3_small_p2_residual_x0_first0.5_64px_at32_60min'
        >>> susie = v | {"kind": "susie", "subgoal_steps": [10, 14]}
        >>> trained_video_dir({"video": susie, "env": {"task": "door-open-v3", "image_size": 64}}).name
        'door-open-v3_susie10-14_small_p2_residual_x0_first0.5_64px_at32_60min'
    """
    v, env = cfg["video"], cfg["env"]
    options = (f"{'_residual' * bool(v['residual'])}{'_x0' * (v['prediction_type'] == 'sample')}{'_ref' * bool(v['reference_plan'])}"
               f"{'_first%g' % v['first_frame_prob'] if v['first_frame_prob'] else ''}{'_clip' * (v['text_encoder'] != 'minilm')}")
    at = f"_at{own_size(cfg)}" if own_size(cfg) else ""  # trained at its own size
    kind = "_susie%d-%d" % tuple(_subgoal_steps(v)) if _kind(v) == "susie" else ""  # the video kind's names stay as they were
    return Path(v["cache_dir"]) / f"{_demo_key(cfg)}{kind}_{v['preset']}{options}_{env['image_size']}px{at}_{v['minutes']}min"


def _demo_key(cfg: dict[str, Any]) -> str:
    """The task part of the cache folders' names: ``env.task``, and ``_expert`` after a LIBERO scene whose demos come from
    the scripted expert (not LIBERO's files), so that the two never share a folder; ``objectnav_<scene>`` for navigation."""
    if cfg.get("demos", {}).get("source") == "objectnav":  # a scene of object navigation (its three targets)
        return f"objectnav_{cfg['env']['scene']}"
    return cfg["env"]["task"] + ("_expert" if libero_demo_source(cfg.get("demos", {})) == "expert" else "")


def _kind(v: dict[str, Any]) -> str:
    """``video.kind`` (``video`` for configs written before it), checked."""
    kind = v.get("kind", "video")
    if kind not in VIDEO_KINDS:
        raise ValueError(f"video.kind={kind!r} is unknown; use video (AVDCVideoModel: a whole plan at once) or susie (SubgoalImageModel)")
    return kind


def _subgoal_steps(v: dict[str, Any]) -> tuple[int, int]:
    """``video.subgoal_steps`` as a ``(low, high)`` pair (an int is both)."""
    steps = v.get("subgoal_steps", [10, 14])
    return (steps, steps) if isinstance(steps, int) else tuple(steps)


def nearest_demo_dir(cfg: dict[str, Any]) -> Path:
    """Where ``video=nearest`` and ``video.edit`` find (or first record) their demos: ``nearest:<dir>``,
    else ``video.edit_demos``, else the demos a trained model was trained on, else the task's cache.

    Examples:
        >>> v = {"model": "nearest", "edit_demos": None, "cache_dir": "runs/video_models"}
        >>> nearest_demo_dir({"video": v, "env": {"task": "door-open-v3", "image_size": 64}}).as_posix()
        'runs/video_models/door-open-v3_demos_64px'
        >>> nearest_demo_dir({"video": {**v, "model": "nearest:my/demos"}, "env": {}}).as_posix()
        'my/demos'
    """
    v, env = cfg["video"], cfg["env"]
    choice = str(v["model"])
    if choice.startswith("nearest:"):
        return Path(choice.removeprefix("nearest:"))
    if v["edit_demos"]:
        return Path(v["edit_demos"])
    if choice not in ("nearest", "oracle"):
        own = trained_video_dir(cfg) / "demos" if choice == "trained" else Path(choice.removeprefix("avdc:").removeprefix("diffusers:")).parent / "demos"
        if any(own.glob("*.npz")):
            return own
    return Path(v["cache_dir"]) / f"{_demo_key(cfg)}_demos_{env['image_size']}px"


def make_video_model(cfg: dict[str, Any], device: torch.device | str = "cpu"):
    """The video model the config asks for (``video.model``), editing retrieved plans when ``video.edit`` is set;
    a diffusion model is trained (when it is trained here) and samples on ``device``.

    Examples:
        >>> v = {"model": "oracle", "model_size": None, "edit": None, "reference_plan": False}
        >>> type(make_video_model({"video": v, "env": {"image_size": 16, "camera": "corner"}})).__name__
        'OracleVideoModel'
    """
    size, env_size = own_size(cfg), cfg["env"]["image_size"]
    if size and (cfg["video"]["edit"] is not None or cfg["video"]["reference_plan"]):  # before any training
        raise ValueError(f"video.model_size={size} plans at its own size, which video.edit and reference_plan models do not: "
                         "add video.model_size=null for them")
    if _kind(cfg["video"]) == "susie" and str(cfg["video"]["model"]) == "trained":
        _check_susie_options(cfg["video"])  # before any training
    model = _base_video_model(cfg, device)
    if isinstance(model, SubgoalImageModel):
        _check_susie_options(cfg["video"])
    if cfg["video"].get("closed_loop"):  # VideoSubgoalTransform reads it (through wrappers) as its replan_each_subgoal
        model.replan_each_subgoal = True
        logger.info("video model: each new subgoal is planned from the current observation (video.closed_loop)")
    model = _wrapped(cfg, model, size, env_size)
    samples = cfg["video"].get("consensus", 1)
    if not (isinstance(samples, int) and (samples == 1 or samples >= 3)):
        raise ValueError(f"video.consensus={samples!r} must be 1 (one plan, the paper's) or an int >= 3 (the medoid of K sampled plans)")
    if samples > 1:
        if video_module(model) is None:  # no network, nothing sampled: an oracle, retrieval
            logger.warning("video.consensus=%d: %s has no network that samples; it plans the same each draw, so its consensus is "
                           "its plan at %dx the cost", samples, type(model).__name__, samples)
        logger.info("video model: each plan is the medoid of %d sampled plans (video.consensus)", samples)
        model = ConsensusVideoModel(model, samples=samples)
    return model


def _check_susie_options(v: dict[str, Any]) -> None:
    """The one-line refusals of the options a SuSIE-style subgoal image model has no use for."""
    for key, fix in (("edit", "null"), ("reference_plan", "false"), ("refine_every", "0")):
        if v.get(key):
            raise ValueError(f"video.{key}={v[key]} is for video models; a SuSIE-style subgoal image model (video.kind=susie) edits one "
                             f"frame at a time: add video.{key}={fix}")


def _wrapped(cfg: dict[str, Any], model, size: int | None, env_size: int):
    """``model`` planning at the env's size (resized from its own) or editing retrieved plans, as the config asks."""
    strength = cfg["video"]["edit"]
    if strength is None and getattr(model, "reference_plan", False):
        strength = 1.0  # a model trained beside retrieved plans plans from one: sample from noise beside it
    if size and isinstance(model, (AVDCVideoModel, SubgoalImageModel)):
        if strength is not None:
            raise ValueError(f"video.model_size={size} plans at its own size, which a reference_plan checkpoint does not: "
                             "add video.model_size=null for it")
        if model.image_size != (size, size):
            raise ValueError(f"video.model_size={size} but the video model plans {model.image_size} frames: give video.model_size={model.image_size[0]}")
        logger.info("video model: planning at %dx%d, plans resized to %dx%d", size, size, env_size, env_size)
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
        logger.info("video model: sampling beside the nearest demo's plan (a reference_plan model, %d DDIM steps)", model.num_inference_steps)
    else:
        logger.info("video model: editing the nearest demo's plan (strength %g: %d of its %d DDIM steps)", strength,
                 max(1, round(model.num_inference_steps * strength)), model.num_inference_steps)
    return RetrievalEditVideoModel(model, retrieval, strength=strength)


ORACLE_FAMILIES = ("metaworld", "kitchen", "libero", "objectnav")


def oracle_family(cfg: dict[str, Any]) -> str:
    """The env family whose scripted expert is ``video=oracle`` for an example's config, read from its demos section.

    Examples:
        >>> oracle_family({"demos": {"source": "kitchen"}}), oracle_family({"demos": {"hdf5_dir": None}}), oracle_family({"demos": {}})
        ('kitchen', 'libero', 'metaworld')
    """
    demos = cfg.get("demos", {})
    if demos.get("source") in ("kitchen", "objectnav"):
        return demos["source"]
    return "libero" if libero_demo_source(demos) is not None else "metaworld"


def oracle_video_model(family: str, *, image_size, camera, max_episode_steps: int | None = None, num_frames: int | None = None):
    """The oracle video model of an env ``family`` (one of :data:`ORACLE_FAMILIES`): its scripted expert, run in a copy
    of each episode's env, planning the frames it passes. The one factory behind ours' ``video=oracle`` and the goals
    ``examples/compare.py`` gives the baselines, so that every method follows the same plans.

    Meta-World's, the kitchen's and LIBERO's experts plan within their own step limits (``max_episode_steps`` is
    unused, so it may be ``None``); object navigation's within the episode's, in ``num_frames`` frames (its default 7 when
    ``None``).

    Examples:
        >>> oracle_video_model("metaworld", image_size=16, camera="corner").image_size
        16
        >>> oracle_video_model("objectnav", image_size=16, camera=None, max_episode_steps=10).max_steps
        10
        >>> oracle_video_model("calvin", image_size=16, camera=None, max_episode_steps=10)
        Traceback (most recent call last):
        ...
        ValueError: no oracle for env family 'calvin'; use one of ('metaworld', 'kitchen', 'libero', 'objectnav')
        >>> oracle_video_model("objectnav", image_size=16, camera=None)
        Traceback (most recent call last):
        ...
        ValueError: the object-navigation oracle plans within the episode's step limit: give max_episode_steps (env.max_episode_steps)
    """
    if family == "metaworld":
        return OracleVideoModel(image_size=image_size, camera=camera)
    if family == "kitchen":  # the kitchen's expert in a copy of its sim
        return KitchenOracle(image_size=image_size, camera=camera)
    if family == "libero":  # LIBERO's scripted expert in a copy of the task
        return LiberoOracle(image_size=image_size, camera=camera)
    if family == "objectnav":  # the navigation expert in a copy of the scene
        if max_episode_steps is None:
            raise ValueError("the object-navigation oracle plans within the episode's step limit: give max_episode_steps (env.max_episode_steps)")
        from torchrl_vg.envs.objectnav import ObjectNavOracle  # (MiniWorld's GL only when used)

        return ObjectNavOracle(image_size=image_size, max_steps=max_episode_steps, **({} if num_frames is None else {"num_frames": num_frames}))
    raise ValueError(f"no oracle for env family {family!r}; use one of {ORACLE_FAMILIES}")


def _base_video_model(cfg: dict[str, Any], device: torch.device | str = "cpu"):
    """The video model of ``video.model``: trained here (cached), a checkpoint, AVDC's, the oracle or retrieval
    (the diffusion models on ``device``)."""
    v, env = cfg["video"], cfg["env"]
    choice = str(v["model"])
    if choice == "oracle":
        return oracle_video_model(oracle_family(cfg), image_size=env["image_size"], camera=env.get("camera"),
                                  max_episode_steps=env.get("max_episode_steps"), num_frames=v.get("num_frames"))
    if choice == "nearest" or choice.startswith("nearest:"):  # retrieval from action-free demos: no training
        return NearestDemoVideoModel(demo_episodes(cfg, nearest_demo_dir(cfg)))
    if choice.startswith("diffusers:"):  # a pretrained pipeline: its own size unless video.model_size gives one
        return _diffusers_video_model(cfg, choice.removeprefix("diffusers:"), device)
    text = make_text_encoder(v["text_encoder"])
    steps = dict(num_inference_steps=v["num_inference_steps"], precision=v["precision"])
    if choice.startswith("avdc:"):
        if text is None:
            raise ValueError(f"video={choice} reads CLIP ViT-B/32 text embeddings: set video.text_encoder=<a folder with "
                             "openai/clip-vit-base-patch32 saved by save_pretrained> (nothing is downloaded)")
        return AVDCVideoModel.from_avdc_checkpoint(choice.removeprefix("avdc:"), text_encoder=text, **steps).to(device)
    if choice != "trained":
        load = load_subgoal_image_model if is_subgoal_image_checkpoint(choice) else load_video_model
        return load(choice, text_encoder=text, **steps).to(device)
    return _trained_video_model(cfg, text, steps, device)


def _diffusers_video_model(cfg: dict[str, Any], folder: str, device: torch.device | str):
    """``video=diffusers:<folder>``: the pipeline saved there, on ``device``; bf16 weights for ``video.precision=bf16``,
    or ``auto`` on a CUDA device that runs bf16 (float32 on CPUs: a pipeline's own bf16 casts cost more there)."""
    v = cfg["video"]
    cuda = torch.device(device).type == "cuda"
    bf16 = v["precision"] == "bf16" or (v["precision"] == "auto" and cuda and resolve_autocast_dtype("auto", device) is not None)
    return DiffusersVideoModel.from_pretrained(folder, device=device, dtype=torch.bfloat16 if bf16 else None,
                                               num_inference_steps=v["num_inference_steps"], pipeline_size=v["model_size"])


def _trained_video_model(cfg: dict[str, Any], text, steps: dict, device: torch.device | str):
    """``video=trained``: the cached model when its ``trained.json`` matches the options, else trained (on); a
    :class:`~torchrl_vg.video.SubgoalImageModel` for ``video.kind=susie``."""
    v, env = cfg["video"], cfg["env"]
    cached = trained_video_dir(cfg)
    done = cached / "trained.json"  # written when the training has used its whole budget
    options = {k: v[k] for k in ("preset", "residual", "prediction_type", "reference_plan", "first_frame_prob", "minutes", "batch_size",
                                 "lr", "text_encoder")} | {"image_size": env["image_size"]}
    if own_size(cfg):  # only then: older trained.json files have no such key
        options["model_size"] = own_size(cfg)
    susie = _kind(v) == "susie"
    if susie:  # likewise
        options |= {"kind": "susie", "subgoal_steps": list(_subgoal_steps(v))}
    ckpt = cached / (SUBGOAL_CHECKPOINT if susie else "video_model.pt")
    load = load_subgoal_image_model if susie else load_video_model
    if not done.exists() and ckpt.exists() and "train_seconds" not in _checkpoint_keys(ckpt):
        logger.info("video model: %s predates trained.json (its options are in the folder's name): taken as finished", cached)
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
        logger.info("video model: reusing %s", ckpt)
        return load(ckpt, text_encoder=text, **steps).to(device)
    demos = demo_episodes(cfg, cached / "demos")
    size = own_size(cfg) or env["image_size"]
    if own_size(cfg):  # the demos stay at the env's size on disk (retrieval reads them); the model trains on copies
        demos = [dataclasses.replace(ep, frames=resize_frames(ep.frames, size)) for ep in demos]
    # the preset's UNet with the text encoder's width: MiniLM's 384 (the default) or CLIP's
    config, diffusion = preset_config(v["preset"], text), dict(residual=v["residual"], prediction_type=v["prediction_type"], text_encoder=text)
    if susie:
        model = SubgoalImageModel(config, image_size=size, subgoal_steps=_subgoal_steps(v), **diffusion, **steps)
    else:
        model = AVDCVideoModel(config, image_size=size, reference_plan=v["reference_plan"], **diffusion, **steps)
    if ckpt.exists():
        logger.info("video model: %s was not finished (killed?): training it on to its %s min", ckpt, v["minutes"])
    what = "SuSIE-style subgoal image model (%d-%d steps ahead)" % _subgoal_steps(v) if susie else "video model"
    logger.info("training the %s %s on %d demos for up to %s min (cached in %s)", v["preset"], what, len(demos), v["minutes"], cached)
    try:
        (train_subgoal_image_model if susie else train_video_model)(
            model, demos, steps=10**9, out_dir=cached, batch_size=v["batch_size"], lr=v["lr"], resume=True,
            max_total_seconds=60 * v["minutes"], sample_every=250, ckpt_every=500, seed=cfg["run"]["seed"],
            first_frame_prob=v["first_frame_prob"], compile=resolve_compile(v["compile"], device), device=device,
        )
    except ValueError as err:
        if "cannot resume" not in str(err):
            raise
        raise ValueError(f"{ckpt} is an unfinished video model of another architecture: delete the folder "
                         "or set video.cache_dir=<another folder>") from err
    done.write_text(json.dumps(options, indent=2))
    return load(ckpt, text_encoder=text, **steps).to(device)


def _checkpoint_keys(file: Path) -> set[str]:
    """The keys of a cached video model checkpoint; a corrupt one is named with the fix."""
    try:
        return set(torch.load(file, map_location="cpu", weights_only=True))
    except Exception as err:  # noqa: BLE001
        raise ValueError(f"{file} cannot be read ({type(err).__name__}: {err}): delete its folder to train the video model again") from err
