"""SuSIE-style subgoals: an image-editing diffusion model, (current frame, task text) -> the frame k steps ahead.

SuSIE (Black et al. 2023) plans one subgoal image at a time: an image-editing diffusion model
(InstructPix2Pix fine-tuned on videos) sees the current camera frame, concatenated to its noisy input,
and the task text, and imagines the frame some steps later; a goal-conditioned policy reaches it; the
next subgoal is imagined from there. The paper's "Ours w/ SuSIE" explores with such subgoals instead of
a video model's plan. Here the editor is the project's AVDC denoiser with one output frame
(:class:`~torchrl_vg.video.AVDCVideoModel` with ``num_frames=1``: its input is already the noisy frame
beside the conditioning frame, and the text joins the step embedding), trained on ``(frame t, frame
t + k)`` pairs of the same action-free demos as the video model, with the video model's loss, EMA,
optimiser, checkpoint fields and DDIM sampler. A plan of ``T`` frames is ``T`` edits, each from the
last (:meth:`SubgoalImageModel.generate`), so everything that consumes a :class:`~torchrl_vg.video_model.VideoModel`
plan works unchanged; :class:`~torchrl_vg.envs.transforms.VideoSubgoalTransform` can also imagine each
new subgoal from the current observation (``closed_loop=True``, SuSIE's own loop).

How it differs from SuSIE: pixels, not Stable Diffusion's latents, and no pretrained weights (nothing
can be downloaded here; the demos are 32-128 px); text guidance only (``guidance_weight``), not
InstructPix2Pix's second, image guidance (the AVDC loss drops the text, never the frame).

``subgoal_steps``: SuSIE draws k per pair from a range (11-14 steps on Bridge, 20 on CALVIN) and clamps
the subgoal at the episode's last frame. The default (10, 14) fits 7-subgoal Meta-World plans: the
scripted experts' door-open / door-close / hammer demos take 64-86 steps, so 7 subgoals of ~12 steps
reach the success frame, and pairs near the end teach the model to stay there once the task is done.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from torchrl_vg.acceleration import grad_scaler, resolve_autocast_dtype
from torchrl_vg.expert_episode import ExpertEpisode
from torchrl_vg.media import save_image_grid
from torchrl_vg.progress import BudgetProgress
from torchrl_vg.video.avdc_unet import AVDCUnetConfig
from torchrl_vg.video.avdc_video_model import AVDCVideoModel, TextEncoder
from torchrl_vg.video.training import _check_training_options, _options, _read_checkpoint, _train_step, _training_state, save_video_model
from torchrl_vg.video_model import VideoModel

logger = logging.getLogger(__name__)

CHECKPOINT = "subgoal_image_model.pt"  # the file train_subgoal_image_model writes in its out_dir
_META = "subgoal_image_model"  # the checkpoint entry that tells it from a video model's


def _check_subgoal_steps(subgoal_steps: int | Sequence[int]) -> tuple[int, int]:
    pair = (subgoal_steps, subgoal_steps) if isinstance(subgoal_steps, int) else tuple(subgoal_steps)
    if len(pair) != 2 or not all(isinstance(k, int) for k in pair) or not 1 <= pair[0] <= pair[1]:
        raise ValueError(f"subgoal_steps={subgoal_steps!r} must be a positive int or a (low, high) range of env steps with 1 <= low <= high")
    return pair


def sample_subgoal_pairs(
    episodes: Sequence[ExpertEpisode],
    batch_size: int,
    subgoal_steps: int | Sequence[int],
    *,
    shift: int = 4,
    first_frame_prob: float = 0.0,
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor, list[str]]:
    """``(current [B, 3, H, W], subgoal [B, 3, H, W], tasks)``: uint8 frame pairs ``(t, min(t + k, last))``
    of random demos, ``t`` uniform over an episode's frames but the last (or its first frame with
    probability ``first_frame_prob``), ``k`` uniform in ``subgoal_steps`` (inclusive), both frames
    shifted together by up to ``shift`` pixels. Written by hand: :func:`~torchrl_vg.video.training.sample_clips`
    spaces its frames to the episode's end, a subgoal pair is a fixed number of steps ahead.

    Examples:
        >>> import torch
        >>> ep = ExpertEpisode(torch.arange(30, dtype=torch.uint8).view(30, 1, 1, 1).expand(30, 3, 4, 4).contiguous(), "t", "task")
        >>> now, later, tasks = sample_subgoal_pairs([ep], 64, (3, 5), shift=0, generator=torch.Generator().manual_seed(0))
        >>> ahead = (later.long() - now.long())[:, 0, 0, 0]
        >>> now.shape, bool(((ahead >= 3) & (ahead <= 5) | (later[:, 0, 0, 0] == 29)).all()), tasks[0]
        (torch.Size([64, 3, 4, 4]), True, 'task')
    """
    low, high = _check_subgoal_steps(subgoal_steps)
    if not episodes:
        raise ValueError("no demo episodes to draw subgoal pairs from: record some with record_expert_episodes")
    currents, subgoals, tasks = [], [], []
    for _ in range(batch_size):
        ep = episodes[int(torch.randint(len(episodes), (1,), generator=generator))]
        last = ep.frames.shape[0] - 1
        t = int(torch.randint(max(last, 1), (1,), generator=generator))
        if first_frame_prob and float(torch.rand((), generator=generator)) < first_frame_prob:
            t = 0
        k = int(torch.randint(low, high + 1, (1,), generator=generator))
        pair = ep.frames[[t, min(t + k, last)]]
        if shift:  # the same crop of both frames (as sample_clips shifts a clip): the motion is unchanged
            h, w = pair.shape[-2:]
            padded = F.pad(pair.float(), (shift,) * 4, mode="replicate")
            dy, dx = (int(v) for v in torch.randint(2 * shift + 1, (2,), generator=generator))
            pair = padded[..., dy : dy + h, dx : dx + w].to(torch.uint8)
        currents.append(pair[0])
        subgoals.append(pair[1])
        tasks.append(ep.task_text)
    return torch.stack(currents), torch.stack(subgoals), tasks


def _autoregress(editor: AVDCVideoModel, pixels: torch.Tensor, tasks: Sequence[str], n: int, **sampling) -> torch.Tensor:
    """``n`` subgoals, each edited from the one before (the first from ``pixels``): uint8 ``[B, n, 3, H, W]``."""
    current, plan = pixels, []
    for _ in range(n):
        current = editor.generate(current, tasks, num_frames=1, **sampling)[:, 0]
        plan.append(current)
    return torch.stack(plan, dim=1)


class SubgoalImageModel(nn.Module, VideoModel):
    """Imagines the frame ``k`` env steps ahead of a frame for a task; a plan is ``num_frames`` of them in a row.

    Args:
        preset: the editor's UNet: an :class:`~torchrl_vg.video.AVDCVideoModel` preset name
            (``"small"``, ``"small_p2"``, ``"tiny"``, ``"avdc"``) or an :class:`~torchrl_vg.video.AVDCUnetConfig`.

    Keyword Args:
        image_size: ``H`` or ``(H, W)`` of the frames it edits.
        num_frames: subgoals per plan (7, as the video model's frames).
        subgoal_steps: ``k``, env steps from a frame to its subgoal: an int or a ``(low, high)`` range
            drawn per training pair (see the module's docstring for the default).
        closed_loop: when a subgoal's step budget ends, imagine the next one from the current
            observation instead of the imagined frame (SuSIE's loop): read by
            :class:`~torchrl_vg.envs.transforms.VideoSubgoalTransform` as its ``replan_each_subgoal``
            default. Off by default: a plan is then made once per start frame, as the video model's.
        text_encoder: ``texts -> [B, L, text_dim]`` (MiniLM, created on first use, if not given).
        **options: the editor's diffusion options, as :class:`~torchrl_vg.video.AVDCVideoModel` takes them
            (``num_inference_steps``, ``guidance_weight``, ``cond_drop_prob``, ``loss_weighting``,
            ``residual``, ``prediction_type``, ``precision``, ...); ``residual=True`` diffuses the
            subgoal's difference from the current frame (an edit: most pixels stay).

    Examples:
        >>> import torch
        >>> text = lambda texts: torch.ones(len(texts), 1, 384)  # any text encoder; the default is MiniLM
        >>> model = SubgoalImageModel("tiny", image_size=8, num_frames=3, text_encoder=text, num_inference_steps=2)
        >>> frames = torch.zeros(2, 3, 8, 8, dtype=torch.uint8)
        >>> plan = model.generate(frames, ["open the door"] * 2)  # 3 subgoals, each edited from the one before
        >>> plan.shape, plan.dtype, model.subgoal_steps
        (torch.Size([2, 3, 3, 8, 8]), torch.uint8, (10, 14))
        >>> model.loss(frames, frames, ["open the door"] * 2).shape
        torch.Size([])
    """

    def __init__(
        self,
        preset: str | AVDCUnetConfig = "small",
        *,
        image_size: int | Sequence[int] = 64,
        num_frames: int = 7,
        subgoal_steps: int | Sequence[int] = (10, 14),
        closed_loop: bool = False,
        text_encoder: TextEncoder | None = None,
        **options,
    ) -> None:
        super().__init__()
        if options.get("reference_plan"):
            raise ValueError("reference_plan=True is a video model's option (it plans beside a retrieved plan); a subgoal image model edits one frame")
        if not (isinstance(num_frames, int) and num_frames >= 1):
            raise ValueError(f"num_frames={num_frames!r} must be a positive int (subgoals per plan)")
        self.subgoal_steps = _check_subgoal_steps(subgoal_steps)
        self.num_frames = num_frames
        #: VideoSubgoalTransform's default for replanning from the current observation at every subgoal
        self.replan_each_subgoal = bool(closed_loop)
        #: the one-frame AVDC denoiser that edits a frame into its subgoal
        self.editor = AVDCVideoModel(preset, image_size=image_size, num_frames=1, text_encoder=text_encoder, **options)

    @property
    def image_size(self) -> tuple[int, int]:
        """``(H, W)`` of the frames it edits."""
        return self.editor.image_size

    def loss(self, current: torch.Tensor, subgoal: torch.Tensor, tasks: Sequence[str]) -> torch.Tensor:
        """The editor's diffusion loss for uint8 pairs ``current`` -> ``subgoal`` (``[B, 3, H, W]`` each)."""
        if subgoal.ndim != 4:
            raise ValueError(f"subgoal must be uint8 [B, 3, H, W] (one frame per current frame), got {subgoal.dtype} {tuple(subgoal.shape)}")
        return self.editor.loss(subgoal.unsqueeze(1), current, tasks)

    @torch.no_grad()
    def generate(
        self,
        pixels: torch.Tensor,
        tasks: Sequence[str],
        *,
        num_frames: int | None = None,
        generator: torch.Generator | None = None,
        num_inference_steps: int | None = None,
    ) -> torch.Tensor:
        """uint8 ``[B, T, 3, H, W]``: subgoal 1 edited from the start frame ``pixels`` (not included), subgoal
        ``i + 1`` from subgoal ``i``; ``num_inference_steps`` DDIM steps per subgoal (default: the editor's)."""
        self.check_inputs(pixels, tasks)
        n = self.num_frames if num_frames is None else num_frames
        if not (isinstance(n, int) and n >= 1):
            raise ValueError(f"num_frames={num_frames!r} must be a positive int (subgoals per plan)")
        return _autoregress(self.editor, pixels, tasks, n, generator=generator, num_inference_steps=num_inference_steps)

    def __repr__(self) -> str:
        return (f"SubgoalImageModel({self.editor.preset_name}, {self.image_size[0]}x{self.image_size[1]}, {self.num_frames} subgoals of "
                f"{self.subgoal_steps[0]}-{self.subgoal_steps[1]} steps{', closed loop' if self.replan_each_subgoal else ''})")


def train_subgoal_image_model(  # the video model's loop (training.train_video_model) on subgoal pairs; read top to bottom
    model: SubgoalImageModel,
    episodes: Sequence[ExpertEpisode],
    *,
    steps: int,
    out_dir: str | Path,
    batch_size: int = 8,
    lr: float = 1e-4,
    time_budget_s: float | None = None,
    max_total_seconds: float | None = None,
    sample_every: int = 250,
    ckpt_every: int = 500,
    seed: int = 0,
    first_frame_prob: float = 0.0,
    resume: bool = False,
    compile: bool = False,
    progress: bool = True,
    device: torch.device | str | None = None,
) -> dict:
    """Trains ``model`` on :func:`sample_subgoal_pairs` of the demos; returns the final stats.

    The same loop, options and files as :func:`~torchrl_vg.video.training.train_video_model` (its
    gradient step with clipping and loss scaling, EMA, Adam, time budgets, resume with the same random
    streams, ``torch.compile``), writing ``subgoal_image_model.pt`` (:func:`load_subgoal_image_model`),
    ``samples/step_XXXXXX.png`` (a demo's frames every ``k`` steps above the EMA model's plan from its
    first frame) and ``generated_vs_real.png``.

    Raises:
        ValueError: no episodes, bad options, or ``resume=True`` on a checkpoint of another model.
        FileExistsError: ``out_dir`` already holds a checkpoint and ``resume`` is False.

    Examples:
        >>> import tempfile, torch
        >>> text = lambda texts: torch.ones(len(texts), 1, 384)
        >>> ep = ExpertEpisode(torch.randint(0, 255, (12, 3, 8, 8), dtype=torch.uint8), "t", "open the door")
        >>> model = SubgoalImageModel("tiny", image_size=8, num_frames=2, subgoal_steps=(2, 3), text_encoder=text, num_inference_steps=2)
        >>> out = tempfile.mkdtemp()
        >>> train_subgoal_image_model(model, [ep], steps=2, out_dir=out, batch_size=2, progress=False)["steps"]
        2
        >>> load_subgoal_image_model(f"{out}/subgoal_image_model.pt", text_encoder=text).subgoal_steps
        (2, 3)
    """
    _check_training_options(episodes, first_frame_prob, sample_every, ckpt_every)
    out = Path(out_dir)
    ckpt = out / CHECKPOINT
    if not resume and ckpt.exists():
        raise FileExistsError(f"{ckpt} already exists: pass resume=True to train it on, or use another out_dir")
    if resume and ckpt.is_file():
        _check_same_plan(ckpt, model)
    (out / "samples").mkdir(parents=True, exist_ok=True)
    editor = model.editor
    if device is not None:
        model.to(device)
    dev = editor.loss_weight.device
    scaler = grad_scaler(dev, resolve_autocast_dtype(editor.precision, dev))
    opt, ema, generator, step, before = _training_state(editor, ckpt, lr=lr, seed=seed, resume=resume)
    model.train()
    if compile:
        logger.info("subgoal image model: compiling the UNet (minutes the first time; cached by torch for later runs)")
        editor.net.compile()  # in place, after the EMA copy, as train_video_model does
    start_time, losses = time.perf_counter(), []
    left = None if max_total_seconds is None else max_total_seconds - before
    budget = min((b for b in (time_budget_s, left) if b is not None), default=float("inf"))
    bar = BudgetProgress(steps, step=step, budget_s=budget, desc="subgoal image model", disable=not progress)
    save = lambda: _save(model, ema, opt, step, ckpt, generator, before + time.perf_counter() - start_time)  # noqa: E731
    try:
        while step < steps and time.perf_counter() - start_time < budget:
            current, subgoal, tasks = sample_subgoal_pairs(episodes, batch_size, model.subgoal_steps, first_frame_prob=first_frame_prob,
                                                           generator=generator)
            if dev.type == "cuda":
                current, subgoal = current.pin_memory(), subgoal.pin_memory()
            losses.append(_train_step(editor, ema, opt, subgoal.unsqueeze(1), current, tasks, None, scaler))
            step += 1
            bar.update(elapsed_s=time.perf_counter() - start_time)
            bar.set_postfix_str(f"step={step}, loss={sum(losses[-50:]) / len(losses[-50:]):.4f}")
            if step % sample_every == 0:
                _write_grid(ema.module, model, episodes[-1], out / "samples" / f"step_{step:06d}.png")
            if step % ckpt_every == 0:
                save()
    finally:
        bar.close()
    save()
    grid = _write_grid(ema.module, model, episodes[-1], out / "generated_vs_real.png")
    stats = {"steps": step, "seconds": time.perf_counter() - start_time, "total_seconds": before + time.perf_counter() - start_time,
             "final_loss": sum(losses[-50:]) / max(len(losses[-50:]), 1)}
    logger.info("subgoal image model: %d steps in %.0f s, loss %.4f; grid %s", step, stats["seconds"], stats["final_loss"], grid)
    return stats


@torch.no_grad()
def _write_grid(editor: AVDCVideoModel, model: SubgoalImageModel, episode: ExpertEpisode, path: Path, *, seed: int = 0) -> Path:
    """A demo's frames every mean-``k`` steps from its first (top) and ``editor``'s plan from that frame (bottom)."""
    was_training = editor.training
    editor.eval()
    k = sum(model.subgoal_steps) / 2
    last = episode.frames.shape[0] - 1
    real = episode.frames[[min(round(i * k), last) for i in range(model.num_frames + 1)]]
    plan = _autoregress(editor, real[:1], [episode.task_text], model.num_frames, generator=torch.Generator().manual_seed(seed))[0]
    editor.train(was_training)
    return save_image_grid([real, torch.cat([real[:1], plan.to(real.device)])], path, scale=2)


def _save(model: SubgoalImageModel, ema, opt, step: int, path: Path, generator: torch.Generator, seconds: float) -> None:
    """The editor's checkpoint as :func:`~torchrl_vg.video.training.save_video_model` writes it (so that its
    resume reads it), plus the entry that makes it a subgoal image model's."""
    editor_file = path.with_name(path.name + ".editor")
    save_video_model(model.editor, ema, opt, step, editor_file, generator=generator, seconds=seconds)
    ckpt = torch.load(editor_file, map_location="cpu", weights_only=True)
    ckpt[_META] = {"subgoal_steps": list(model.subgoal_steps), "num_frames": model.num_frames}
    partial = path.with_name(path.name + ".partial")
    torch.save(ckpt, partial)
    partial.replace(path)  # a kill while saving leaves the last whole checkpoint
    editor_file.unlink()


def _read(file: Path, *, own: bool = False) -> tuple[dict, AVDCUnetConfig]:
    """The checkpoint and its UNet config, or a one-line ``ValueError`` naming the file (torch's own message on a
    file it cannot unpickle is a page long); ``own``: a training's own checkpoint (the fix: delete it), else a file
    the caller gave (the fix: give one of ours)."""
    try:
        return _read_checkpoint(file, own=own)
    except ValueError as err:
        cause = err.__cause__ or err
        text = str(cause).strip()
        detail = f": {text}" if text and "\n" not in text and len(text) < 100 else ""
        fix = "delete it and train again, or give another checkpoint" if own else "give a checkpoint that train_subgoal_image_model wrote"
        raise ValueError(f"{file} is not a readable subgoal image model checkpoint ({type(cause).__name__}{detail}); {fix}") from err


def _check_same_plan(path: Path, model: SubgoalImageModel) -> None:
    ckpt, _ = _read(path, own=True)
    meta = ckpt.get(_META)
    if meta is None:
        raise ValueError(f"cannot resume from {path}: it holds a video model, not a subgoal image model; use another out_dir")
    if tuple(meta["subgoal_steps"]) != model.subgoal_steps:
        raise ValueError(f"cannot resume from {path}: it was trained with subgoal_steps={tuple(meta['subgoal_steps'])}, not "
                         f"{model.subgoal_steps}; use those, another out_dir, or resume=False")


def is_subgoal_image_checkpoint(path: str | Path) -> bool:
    """Whether ``path`` is a checkpoint of :func:`train_subgoal_image_model` (``False`` for a video model's
    checkpoint or any other file).

    Examples:
        >>> import tempfile
        >>> is_subgoal_image_checkpoint(tempfile.mkdtemp() + "/missing.pt")
        False
    """
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    except Exception:  # noqa: BLE001 - unreadable or missing: not one
        return False
    return isinstance(ckpt, dict) and _META in ckpt


def load_subgoal_image_model(path: str | Path, *, text_encoder: TextEncoder | None = None, use_ema: bool = True, closed_loop: bool = False,
                             **options) -> SubgoalImageModel:
    """Loads a model written by :func:`train_subgoal_image_model` (EMA weights by default, ``weights_only=True``);
    ``options`` are sampling options (``num_inference_steps``, ``precision``, ``guidance_weight``).

    Raises:
        FileNotFoundError: no file at ``path``.
        ValueError: an unreadable file, or a video model's checkpoint (the message says how to load it).

    Examples:
        >>> import tempfile
        >>> load_subgoal_image_model(tempfile.mkdtemp() + "/missing.pt")
        Traceback (most recent call last):
        ...
        FileNotFoundError: no subgoal image model checkpoint at ...missing.pt; train one with train_subgoal_image_model (or video.kind=susie)
    """
    file = Path(path)
    if not file.is_file():
        raise FileNotFoundError(f"no subgoal image model checkpoint at {file}; train one with train_subgoal_image_model (or video.kind=susie)")
    ckpt, config = _read(file)
    meta = ckpt.get(_META)
    if meta is None:
        raise ValueError(f"{file} holds a video model, not a subgoal image model: load it with load_video_model (video=<its path>)")
    model = SubgoalImageModel(config, image_size=tuple(ckpt["image_size"]), num_frames=meta["num_frames"], subgoal_steps=tuple(meta["subgoal_steps"]),
                              closed_loop=closed_loop, text_encoder=text_encoder, **_options(ckpt), **options)
    model.editor.load_state_dict(ckpt["ema" if use_ema else "model"])
    return model.eval()
