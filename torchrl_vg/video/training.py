"""Training a video model on action-free demonstrations (frames only).

Each sample is a clip of one demo: a random start frame, then ``num_frames`` frames spaced uniformly
from it to the episode's end (the success frame), shifted together by a few pixels (light
augmentation). An EMA of the weights is kept; checkpoints and grids of generated vs real frames are
written to the run folder as training goes.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import os
import time
from collections.abc import Sequence
from pathlib import Path

import torch
import torch.nn.functional as F

from torchrl_vg.acceleration import grad_scaler, resolve_autocast_dtype
from torchrl_vg.expert_episode import ExpertEpisode, episode_keyframes
from torchrl_vg.image_size import as_image_size
from torchrl_vg.media import save_image_grid
from torchrl_vg.modules.ema import PolicyEMA
from torchrl_vg.progress import BudgetProgress
from torchrl_vg.video.avdc_unet import AVDCUnetConfig
from torchrl_vg.video.avdc_video_model import AVDCVideoModel
from torchrl_vg.video.nearest_demo import NearestDemoVideoModel
from torchrl_vg.video_model import video_module

logger = logging.getLogger(__name__)


def sample_clips(
    episodes: Sequence[ExpertEpisode],
    batch_size: int,
    num_frames: int,
    *,
    shift: int = 4,
    first_frame_prob: float = 0.0,
    generator: torch.Generator | None = None,
    return_index: bool = False,
) -> tuple:
    """``(start [B, 3, H, W], frames [B, T, 3, H, W], tasks)`` uint8 clips from random demos (and,
    with ``return_index``, the ``(episode index, start frame)`` of each clip as a fourth item).

    A clip starts at a uniformly drawn frame of its episode, or, with probability
    ``first_frame_prob``, at the episode's first frame (the reset frame, which every evaluation
    episode and every video-guided rollout plans from first; a uniform draw starts there once in
    ~80 clips of a door-open demo).

    Examples:
        >>> import torch
        >>> ep = ExpertEpisode(torch.arange(10, dtype=torch.uint8).view(10, 1, 1, 1).expand(10, 3, 8, 8).contiguous(), "t", "task")
        >>> start, frames, tasks = sample_clips([ep], 2, 3, shift=0, generator=torch.Generator().manual_seed(0))
        >>> frames.shape, bool((frames[:, -1] == 9).all())
        (torch.Size([2, 3, 3, 8, 8]), True)
    """
    starts, clips, tasks, index = [], [], [], []
    for _ in range(batch_size):
        e = int(torch.randint(len(episodes), (1,), generator=generator))
        ep = episodes[e]
        s = int(torch.randint(max(ep.frames.shape[0] - 1, 1), (1,), generator=generator))
        if first_frame_prob and float(torch.rand((), generator=generator)) < first_frame_prob:
            s = 0  # drawn only when asked, so that the default keeps the clip stream of older runs
        clip = episode_keyframes(ep, num_frames, s)
        if shift:
            h, w = clip.shape[-2:]
            padded = F.pad(clip.float(), (shift,) * 4, mode="replicate")
            dy, dx = (int(v) for v in torch.randint(2 * shift + 1, (2,), generator=generator))
            clip = padded[..., dy : dy + h, dx : dx + w].to(torch.uint8)
        starts.append(clip[0])
        clips.append(clip[1:])
        tasks.append(ep.task_text)
        index.append((e, s))
    out = (torch.stack(starts), torch.stack(clips), tasks)
    return (*out, index) if return_index else out


class LeaveOneOutPlans:
    """Reference plans for training a ``reference_plan`` video model: for a clip starting at frame
    ``s`` of demo ``e``, the plan of the nearest frame of any *other* demo of its task
    (:class:`~torchrl_vg.video.NearestDemoVideoModel` with ``exclude``): a layout the demos do not
    have, as at planning time. Matches are cached per ``(e, s)`` and made on the unshifted frame,
    so that the clip's shift augmentation is one more difference the model learns to correct.

    Written by hand: a training-time view of the retrieval model, which neither torchrl nor
    diffusers has.

    Examples:
        >>> import torch
        >>> ramp = lambda v: torch.full((6, 3, 8, 8), v, dtype=torch.uint8) + torch.arange(6, dtype=torch.uint8).view(6, 1, 1, 1)
        >>> demos = [ExpertEpisode(ramp(0), "t", "task"), ExpertEpisode(ramp(100), "t", "task"), ExpertEpisode(ramp(10), "t", "task")]
        >>> plans = LeaveOneOutPlans(demos, num_frames=2)
        >>> plans([(0, 0)]).shape, plans.last_match
        (torch.Size([1, 2, 3, 8, 8]), [(2, 0)])
    """

    def __init__(self, episodes: Sequence[ExpertEpisode], num_frames: int) -> None:
        counts = collections.Counter(ep.task_text for ep in episodes)
        if not counts or min(counts.values()) < 2:
            raise ValueError(
                f"a reference_plan video model trains on leave-one-out plans: it needs >= 2 demos of each task, got {dict(counts)}"
            )
        self.episodes, self.num_frames = list(episodes), num_frames
        self.retrieval = NearestDemoVideoModel(self.episodes, num_frames=num_frames)
        self._matches: dict[tuple[int, int], tuple[int, int]] = {}
        #: the ``(episode index, frame)`` each reference plan of the last call continues from
        self.last_match: list[tuple[int, int]] = []

    def __call__(self, index: Sequence[tuple[int, int]]) -> torch.Tensor:
        """uint8 ``[B, T, 3, H, W]`` reference plans of the clips starting at ``index`` (``(episode, frame)`` each)."""
        todo = [i for i in dict.fromkeys(index) if i not in self._matches]
        for task in dict.fromkeys(self.episodes[e].task_text for e, _ in todo):
            rows = [(e, s) for e, s in todo if self.episodes[e].task_text == task]
            frames = torch.stack([self.episodes[e].frames[s] for e, s in rows])
            for row, match in zip(rows, self.retrieval.nearest(frames, task, exclude=[e for e, _ in rows])):
                self._matches[row] = match
        self.last_match = [self._matches[i] for i in index]
        return torch.stack([episode_keyframes(self.episodes[e], self.num_frames, s)[1:] for e, s in self.last_match])


def train_video_model(  # over 80 lines with its 45-line docstring; the body is one loop, read top to bottom
    model: AVDCVideoModel,
    episodes: Sequence[ExpertEpisode],
    *,
    steps: int,
    out_dir: str | Path,
    batch_size: int = 8,
    lr: float = 1e-4,
    time_budget_s: float | None = None,
    sample_every: int = 250,
    ckpt_every: int = 500,
    seed: int = 0,
    first_frame_prob: float = 0.0,
    resume: bool = False,
    compile: bool = False,
    progress: bool = True,
    max_total_seconds: float | None = None,
    device: torch.device | str | None = None,
) -> dict:
    """Trains ``model`` on the demos' frames; returns the final stats.

    Stops after ``steps`` steps in all or ``time_budget_s`` seconds of this call, whichever comes
    first. Writes ``video_model.pt`` (weights, EMA, optimiser, clip sampler state, config) every
    ``ckpt_every`` steps and at the end, and ``samples/step_XXXXXX.png`` grids (real frames above the
    EMA model's plan, from the first frame of a demo) every ``sample_every`` steps. With
    ``resume=True``, a ``video_model.pt`` already in ``out_dir`` is continued from its step (weights,
    EMA, optimiser and random states as they were, ``lr`` as given now: the same weights as one
    uninterrupted run); without one, training starts afresh. ``max_total_seconds``: also stop once
    the training time summed over resumes (kept in the checkpoint) reaches it, e.g. to finish a
    killed run within its original budget. ``first_frame_prob``: see
    :func:`sample_clips` (the share of clips that start at an episode's first frame). A
    ``reference_plan`` model trains with :class:`LeaveOneOutPlans` references (it needs two demos or
    more; the grids then show the reference too). ``device``: the model (and its EMA and optimiser) is
    moved there first; the uint8 clips are drawn on the CPU and moved once per batch (from pinned memory
    on CUDA). ``compile``:
    ``torch.compile`` the training network in place (state dict names unchanged; the EMA copy that
    draws the sample grids stays eager); its speed-up and compile time: ``bench/video_speed.py --train
    --compile`` (see :mod:`torchrl_vg.acceleration`). With a time budget that the steps would outlast,
    the progress bar counts the budget's minutes.

    Raises:
        ValueError: no episodes, ``sample_every`` / ``ckpt_every`` below 1, or ``resume=True`` on a checkpoint of
            another architecture.
        FileExistsError: ``out_dir`` already holds a ``video_model.pt`` and ``resume`` is False.

    Examples:
        >>> import tempfile, torch
        >>> from torchrl_vg.data.demos import ExpertEpisode
        >>> text = lambda texts: torch.ones(len(texts), 1, 384)  # any text encoder; the default is MiniLM
        >>> ep = ExpertEpisode(torch.randint(0, 255, (6, 3, 8, 8), dtype=torch.uint8), "t", "open the door")
        >>> out = tempfile.mkdtemp()
        >>> model = AVDCVideoModel("tiny", image_size=8, num_frames=2, text_encoder=text, num_inference_steps=2)
        >>> train_video_model(model, [ep], steps=2, out_dir=out, batch_size=2, progress=False)["steps"]
        2
        >>> again = AVDCVideoModel("tiny", image_size=8, num_frames=2, text_encoder=text, num_inference_steps=2)
        >>> train_video_model(again, [ep], steps=3, out_dir=out, batch_size=2, resume=True, progress=False)["steps"]
        3
    """
    _check_training_options(episodes, first_frame_prob, sample_every, ckpt_every)
    out = Path(out_dir)
    if not resume and (out / "video_model.pt").exists():
        raise FileExistsError(f"{out / 'video_model.pt'} already exists: pass resume=True to train it on, or use another out_dir")
    (out / "samples").mkdir(parents=True, exist_ok=True)
    if device is not None:
        model.to(device)
    pin = model.loss_weight.device.type == "cuda"
    # float16 autocast (precision fp16, or auto on a GPU without bf16) scales the loss; a fresh scale on resume
    scaler = grad_scaler(model.loss_weight.device, resolve_autocast_dtype(model.precision, model.loss_weight.device))
    opt, ema, generator, step, before = _training_state(model, out / "video_model.pt", lr=lr, seed=seed, resume=resume)
    references = LeaveOneOutPlans(episodes, model.num_frames) if model.reference_plan else None
    grid_reference = None if references is None else references([(len(episodes) - 1, 0)])  # the grids' episode: the last
    model.train()
    if compile:
        logger.info("video model: compiling the UNet (minutes the first time; cached by torch for later runs)")
        model.net.compile()  # in place, after the EMA copy: checkpoints keep their names, grids stay eager
    start_time, losses = time.perf_counter(), []
    left = None if max_total_seconds is None else max_total_seconds - before
    budget = min((b for b in (time_budget_s, left) if b is not None), default=float("inf"))  # seconds for this call
    total = lambda: before + time.perf_counter() - start_time  # noqa: E731
    # a budget in time (steps=10**9 as the example gives): the bar counts the budget's minutes, not steps
    bar = BudgetProgress(steps, step=step, budget_s=budget, desc="video model", disable=not progress)
    try:
        while step < steps and time.perf_counter() - start_time < budget:
            start, frames, tasks, index = sample_clips(
                episodes, batch_size, model.num_frames, first_frame_prob=first_frame_prob, generator=generator, return_index=True
            )
            reference = None if references is None else references(index)
            if pin:
                frames, start = frames.pin_memory(), start.pin_memory()
            losses.append(_train_step(model, ema, opt, frames, start, tasks, reference, scaler))
            step += 1
            bar.update(elapsed_s=time.perf_counter() - start_time)
            bar.set_postfix_str(f"step={step}, loss={sum(losses[-50:]) / len(losses[-50:]):.4f}")
            if step % sample_every == 0:
                write_sample_grid(ema.module, episodes[-1], out / "samples" / f"step_{step:06d}.png", reference=grid_reference)
            if step % ckpt_every == 0:
                save_video_model(model, ema, opt, step, out / "video_model.pt", generator=generator, seconds=total())
    finally:
        bar.close()
    save_video_model(model, ema, opt, step, out / "video_model.pt", generator=generator, seconds=total())
    grid = write_sample_grid(ema.module, episodes[-1], out / "generated_vs_real.png", reference=grid_reference)
    stats = {"steps": step, "seconds": time.perf_counter() - start_time, "total_seconds": total(),
             "final_loss": sum(losses[-50:]) / max(len(losses[-50:]), 1)}
    logger.info("video model: %d steps in %.0f s, loss %.4f; grid %s", step, stats["seconds"], stats["final_loss"], grid)
    return stats


def _training_state(model: AVDCVideoModel, ckpt: Path, *, lr: float, seed: int, resume: bool):
    """``(optimiser, EMA, clip generator, step, seconds of earlier calls)``: fresh, or from ``ckpt`` with ``resume``."""
    generator = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    opt = torch.optim.Adam(model.parameters(), lr=lr, betas=(0.9, 0.99))
    ema = PolicyEMA(model, max_decay=0.999)
    step, before = 0, 0.0  # steps and training seconds of earlier calls
    if resume and ckpt.is_file():
        step, before = _resume(ckpt, model, ema, opt, generator, seed=seed)
        for group in opt.param_groups:
            group["lr"] = lr
        logger.info("video model: resuming %s at step %d", ckpt, step)
    return opt, ema, generator, step, before


def _check_training_options(episodes: Sequence[ExpertEpisode], first_frame_prob: float, sample_every: int, ckpt_every: int) -> None:
    if not episodes:
        raise ValueError("no demo episodes to train on: record some with record_expert_episodes")
    if not 0.0 <= first_frame_prob <= 1.0:
        raise ValueError(f"first_frame_prob={first_frame_prob!r} must be in [0, 1]")
    for name, value in (("sample_every", sample_every), ("ckpt_every", ckpt_every)):
        if not (isinstance(value, int) and value >= 1):
            raise ValueError(f"{name}={value!r} must be an int >= 1 (steps between {'sample grids' if name == 'sample_every' else 'checkpoints'})")


def _train_step(model: AVDCVideoModel, ema: PolicyEMA, opt: torch.optim.Optimizer, frames, start, tasks, reference,
                scaler: torch.amp.GradScaler) -> float:
    """One gradient step of the diffusion loss (gradient norm clipped at 1), then the EMA; returns the loss.
    ``scaler`` (:func:`~torchrl_vg.acceleration.grad_scaler`) scales the loss under float16 autocast; a
    disabled one changes nothing."""
    loss = model.loss(frames, start, tasks, reference=reference)
    opt.zero_grad()
    scaler.scale(loss).backward()
    scaler.unscale_(opt)
    torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
    scaler.step(opt)
    scaler.update()
    ema.step()
    return loss.item()


def _resume(path: Path, model: AVDCVideoModel, ema: PolicyEMA, opt: torch.optim.Optimizer, generator: torch.Generator,
            *, seed: int) -> tuple[int, float]:
    """Loads a :func:`save_video_model` checkpoint into the training state; returns its step and
    training seconds (0 for checkpoints written before they were recorded)."""
    ckpt, config = _read_checkpoint(path, own=True)
    step = int(ckpt["step"])
    if (config != model.net.config or tuple(ckpt["image_size"]) != tuple(model.image_size) or ckpt["num_frames"] != model.num_frames
            or _options(ckpt) != _options(model)):
        changed = [f.name for f in dataclasses.fields(config) if getattr(config, f.name) != getattr(model.net.config, f.name)]
        changed += [k for k, v in _options(ckpt).items() if v != _options(model)[k]]
        raise ValueError(
            f"cannot resume from {path}: it holds another model ({', '.join(changed) or 'image_size/num_frames'} "
            "differ); use the same preset and sizes, another out_dir, or resume=False"
        )
    model.load_state_dict(ckpt["model"])
    opt.load_state_dict(ckpt["optimizer"])
    # ema.step() runs once per training step, so the EMA's own step count is the checkpoint's step
    ema.restore(ckpt["ema"], step=step)
    # checkpoints written before the random states were saved resume with fresh streams
    if "generator" in ckpt:
        generator.set_state(ckpt["generator"])
    else:
        generator.manual_seed(seed + step)
    if "torch_rng" in ckpt:
        torch.set_rng_state(ckpt["torch_rng"])
    else:
        torch.manual_seed(seed + step)
    return step, float(ckpt.get("train_seconds", 0.0))


def _options(source: AVDCVideoModel | dict) -> dict:
    """The diffusion options a checkpoint records (those written before them had the defaults)."""
    if isinstance(source, dict):
        return {"residual": source.get("residual", False), "prediction_type": source.get("prediction_type", "v_prediction")}
    return {"residual": source.residual, "prediction_type": source.prediction_type}


def _read_checkpoint(file: Path, *, own: bool = False) -> tuple[dict, AVDCUnetConfig]:
    """The checkpoint dict of :func:`save_video_model` and its UNet config (``weights_only=True``). A file that is not
    one is named in one line: ``own`` (a training's own checkpoint, e.g. one cut short) advises deleting it; a file
    the caller gave is not called corrupt (it may be another program's), the fix is to give one of ours."""
    fix = "delete it and train again, or give another checkpoint" if own else \
        "give a checkpoint that train_video_model wrote (examples/train_video_model.py: <out_dir>/video_model.pt)"
    try:
        ckpt = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001
        cause = str(err).strip().splitlines()[0][:100] if str(err).strip() else ""
        raise ValueError(f"{file} is not a torchrl_vg video model checkpoint: torch cannot read it ({type(err).__name__}"
                         f"{': ' + cause if cause else ''}); {fix}") from err
    if not (isinstance(ckpt, dict) and isinstance(ckpt.get("config"), dict)):
        what = f"a dict with keys {sorted(map(str, ckpt))[:6]}" if isinstance(ckpt, dict) else f"a {type(ckpt).__name__}"
        raise ValueError(f"{file} is not a torchrl_vg video model checkpoint: it holds {what}, not a UNet 'config'; {fix}")
    try:
        config = AVDCUnetConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in ckpt["config"].items()})
    except TypeError as err:
        raise ValueError(f"{file} is not a torchrl_vg video model checkpoint of this version: its UNet config does not fit ({err}); {fix}") from err
    return ckpt, config


@torch.no_grad()
def write_sample_grid(
    model: AVDCVideoModel, episode: ExpertEpisode, path: Path, *, seed: int = 0, reference: torch.Tensor | None = None
) -> Path:
    """Real frames of ``episode`` (top) and the model's plan from its first frame (bottom), saved
    as an image at ``path`` (returned). A ``reference_plan`` model plans beside ``reference``
    (uint8 ``[1, T, 3, H, W]``, e.g. :class:`LeaveOneOutPlans` of the episode's first frame),
    drawn between the two.

    Examples:
        >>> import tempfile, torch
        >>> from pathlib import Path
        >>> text = lambda texts: torch.ones(len(texts), 1, 384)
        >>> model = AVDCVideoModel("tiny", image_size=8, num_frames=2, text_encoder=text, num_inference_steps=2)
        >>> ep = ExpertEpisode(torch.zeros(5, 3, 8, 8, dtype=torch.uint8), "t", "open the door")
        >>> write_sample_grid(model, ep, Path(tempfile.mkdtemp()) / "grid.png").suffix
        '.png'
    """
    was_training = model.training
    model.eval()
    real = episode_keyframes(episode, model.num_frames)
    rows = [real] if reference is None else [real, torch.cat([real[:1], reference[0]])]
    plan = model.generate(real[:1], [episode.task_text], generator=torch.Generator().manual_seed(seed), reference=reference)[0]
    model.train(was_training)
    return save_image_grid([*rows, torch.cat([real[:1], plan])], path, scale=2)


def save_video_model(
    model: AVDCVideoModel, ema: PolicyEMA, opt: torch.optim.Optimizer, step: int, path: Path, *, generator: torch.Generator | None = None,
    seconds: float = 0.0,
) -> None:
    """Writes the training state of :func:`train_video_model` to ``path`` (loaded with
    ``weights_only=True`` by :func:`load_video_model` and by ``train_video_model(..., resume=True)``);
    ``seconds``: the training time so far, over resumes.

    Examples:
        >>> import tempfile, torch
        >>> from pathlib import Path
        >>> text = lambda texts: torch.ones(len(texts), 1, 384)
        >>> model = AVDCVideoModel("tiny", image_size=8, num_frames=2, text_encoder=text)
        >>> path = Path(tempfile.mkdtemp()) / "video_model.pt"
        >>> save_video_model(model, PolicyEMA(model), torch.optim.Adam(model.parameters()), 0, path)
        >>> load_video_model(path, text_encoder=text).num_frames
        2
    """
    # the clip sampler's and the global generator's (diffusion noise, timesteps) states: a resumed run goes on
    # exactly as an uninterrupted one
    extra = {"torch_rng": torch.get_rng_state()} | ({} if generator is None else {"generator": generator.get_state()})
    torch.save(
        {
            "config": dataclasses.asdict(model.net.config),
            "image_size": list(model.image_size),
            "num_frames": model.num_frames,
            **_options(model),
            "step": step,
            "train_seconds": float(seconds),
            "model": model.state_dict(),
            "ema": ema.module.state_dict(),
            "optimizer": opt.state_dict(),
            **extra,
        },
        partial := Path(path).with_name(Path(path).name + ".partial"),
    )
    os.replace(partial, path)  # a kill while saving leaves the last whole checkpoint, not a truncated one


def load_video_model(path: str | Path, *, text_encoder=None, use_ema: bool = True, **kwargs) -> AVDCVideoModel:
    """Loads a model written by :func:`train_video_model` (EMA weights by default).

    Raises:
        FileNotFoundError / ValueError: missing or unreadable checkpoint (the message names it).

    Examples:
        >>> import tempfile
        >>> load_video_model(tempfile.mkdtemp() + "/missing.pt")
        Traceback (most recent call last):
        ...
        FileNotFoundError: no video model checkpoint at ...missing.pt; train one with examples/train_video_model.py
    """
    file = Path(path)
    if not file.is_file():
        raise FileNotFoundError(f"no video model checkpoint at {file}; train one with examples/train_video_model.py")
    ckpt, config = _read_checkpoint(file)
    model = AVDCVideoModel(config, image_size=tuple(ckpt["image_size"]), num_frames=ckpt["num_frames"], text_encoder=text_encoder,
                           **_options(ckpt), **kwargs)
    model.load_state_dict(ckpt["ema" if use_ema else "model"])
    return model.eval()


def check_video_model(video_model, image_size, *, name: str, text_fix: str) -> None:
    """Fails at start-up, not at the first plan, when ``video_model`` (or the diffusion model an edit
    wrapper holds) plans frames of another size than ``image_size``, or is a checkpoint wanting text
    embeddings other than MiniLM's 384-d with no text encoder given. ``name`` names the model in the
    error and ``text_fix`` says how the caller gives a text encoder.

    Examples:
        >>> model = AVDCVideoModel("tiny", image_size=8, num_frames=2, text_encoder=lambda texts: torch.ones(len(texts), 1, 384))
        >>> check_video_model(model, 8, name="video=x.pt", text_fix="pass one")
        >>> check_video_model(model, 16, name="video=x.pt", text_fix="pass one")
        Traceback (most recent call last):
        ...
        ValueError: the video model plans (8, 8) frames but env.image_size=16: give env.image_size=8 (or preset=...) or a video model of that size
    """
    inner = video_module(video_model) or video_model  # the diffusion model inside its edit, resize or consensus wrappers
    size = getattr(video_model, "image_size", getattr(inner, "image_size", None))  # a resize wrapper plans at its own
    if size is not None and as_image_size(size) != as_image_size(image_size):
        raise ValueError(f"the video model plans {as_image_size(size)} frames but env.image_size={image_size}: give "
                         f"env.image_size={as_image_size(size)[0]} (or preset=...) or a video model of that size")
    inner = getattr(inner, "editor", inner)  # a SuSIE-style subgoal image model's diffusion model
    if isinstance(inner, AVDCVideoModel) and inner.text_encoder is None and inner.net.config.text_dim != 384:
        raise ValueError(f"{name} reads {inner.net.config.text_dim}-d text embeddings, not MiniLM's 384: {text_fix}")
