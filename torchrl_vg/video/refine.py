"""Closing the loop: the video model fine-tuned on the agent's own successful video-guided episodes.

The paper's video model is trained once on action-free demos and then frozen. Here, every ``every``
video-guided episodes, the successful ones (the env's ``success`` flag, nothing else) join the
model's training clips and the model is fine-tuned for a budget (steps and/or seconds); the next
plans come from the refined weights. The training clips are drawn as
:func:`~torchrl_vg.video.training.train_video_model` draws them (:func:`~torchrl_vg.video.training.sample_clips`),
each step is its ``_train_step``, with this component's own optimiser and EMA::

    collector.step(i)  ->  video-guided episodes (frames, success, task)  ->  refiner.observe(...)
                                                           every `every` episodes:
                           kept successes (+ the demos)  ->  fine-tune `steps`  ->  EMA weights plan

Training weights and planning weights are two sets: the optimiser moves the training weights, the
model plans with their EMA (copied into the model in place after each round), as a trained video
model plans with its EMA. Written by hand: neither TorchRL nor diffusers refines a planner on its
own rollouts.
"""

from __future__ import annotations

import collections
import logging
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import torch

from torchrl_vg.acceleration import grad_scaler, resolve_autocast_dtype
from torchrl_vg.expert_episode import ExpertEpisode
from torchrl_vg.video.avdc_video_model import AVDCVideoModel
from torchrl_vg.video.resized import resize_frames
from torchrl_vg.video.training import sample_clips, _train_step
from torchrl_vg.video_model import video_module

logger = logging.getLogger(__name__)


def trainable_video_model(video_model) -> AVDCVideoModel:
    """The :class:`AVDCVideoModel` that plans for ``video_model`` (itself, or the diffusion model inside its resize,
    edit or consensus wrappers), or a one-line ``ValueError`` when there is none to fine-tune.

    Examples:
        >>> from torchrl_vg.video import OracleVideoModel
        >>> trainable_video_model(OracleVideoModel(image_size=16))
        Traceback (most recent call last):
        ...
        ValueError: video refinement fine-tunes a diffusion video model (AVDCVideoModel), not OracleVideoModel: use video.model=trained or a checkpoint, or video.refine_every=0
    """
    inner = video_module(video_model)  # itself, or the module inside its wrappers
    if not isinstance(inner, AVDCVideoModel):
        raise ValueError(f"video refinement fine-tunes a diffusion video model (AVDCVideoModel), not {type(video_model).__name__}: "
                         "use video.model=trained or a checkpoint, or video.refine_every=0")
    if inner.reference_plan:
        raise ValueError("video refinement cannot fine-tune a reference_plan video model (its clips need leave-one-out plans): "
                         "use one trained without reference_plan, or video.refine_every=0")
    return inner


class _NetEMA:
    """The EMA of the network's weights, stepped by ``_train_step`` (its ``ema.step()``), at a constant ``decay`` from
    the first step: it starts at the model's planning weights (the base model's EMA), which a warm-up (diffusers'
    default: decay 0 at the first step) would throw away for the first few fine-tuning steps' weights."""

    def __init__(self, net: torch.nn.Module, decay: float) -> None:
        from diffusers.training_utils import EMAModel  # here: it imports every diffusers model (PolicyEMA says why)

        self.net = net
        self.average = EMAModel(net.parameters(), decay=decay, min_decay=decay, use_ema_warmup=False)
        self.average.optimization_step = 10**9  # past any warm-up: EMAModel.get_decay returns ``decay`` itself

    def step(self) -> None:
        self.average.step(self.net.parameters())


class VideoModelRefiner:
    """Keeps the successful video-guided episodes and fine-tunes the video model on them on a schedule.

    Args:
        video_model: the video model the collector plans with: an :class:`AVDCVideoModel`, or a wrapper holding one
            as ``.model`` (:class:`~torchrl_vg.video.ResizedVideoModel`; episodes are resized to its size). Anything
            else (the oracle, retrieval, a diffusers pipeline) is refused with a ``ValueError``.

    Keyword Args:
        every: video-guided episodes between fine-tuning rounds (over all tasks).
        steps: gradient steps per round.
        seconds: also stop a round after this many seconds (``None``: the steps alone).
        max_episodes: successful episodes kept (the oldest dropped first).
        min_episodes: no round until this many successes are kept (a round on one or two would fit their layouts).
        demos: the model's original training episodes, mixed into the clips so that it keeps what it knew;
            ``None``: the kept episodes alone.
        kept_share: share of each batch drawn from the kept episodes when ``demos`` are given.
        batch_size, lr, first_frame_prob: as :func:`~torchrl_vg.video.training.train_video_model`'s.
        ema_decay: the planning weights' EMA decay, constant from the base model's weights (0.99: a window of
            ~100 steps, about one round of the default's).
        seed: seeds the clip draws.

    Examples:
        >>> import torch
        >>> text = lambda texts: torch.ones(len(texts), 1, 384)
        >>> model = AVDCVideoModel("tiny", image_size=8, num_frames=2, text_encoder=text, num_inference_steps=2)
        >>> refiner = VideoModelRefiner(model, every=2, steps=3, batch_size=2, min_episodes=1)
        >>> frames = torch.randint(0, 255, (6, 3, 8, 8), dtype=torch.uint8)
        >>> refiner.observe(frames, True, "open the door") is None  # 1 episode seen: not yet
        True
        >>> stats = refiner.observe(frames, False, "open the door")  # 2: a round on the one kept success
        >>> len(refiner.episodes), stats["refine/steps"], stats["refine/clips"]
        (1, 3, 6)
    """

    def __init__(
        self,
        video_model,
        *,
        every: int,
        steps: int = 100,
        seconds: float | None = None,
        max_episodes: int = 50,
        min_episodes: int = 5,
        demos: Sequence[ExpertEpisode] | None = None,
        kept_share: float = 0.5,
        batch_size: int = 8,
        lr: float = 3e-4,
        first_frame_prob: float = 0.0,
        ema_decay: float = 0.99,
        seed: int = 0,
    ) -> None:
        for name, value in (("every", every), ("steps", steps), ("max_episodes", max_episodes), ("min_episodes", min_episodes),
                            ("batch_size", batch_size)):
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"{name}={value!r} must be an int >= 1")
        if seconds is not None and not seconds > 0:
            raise ValueError(f"seconds={seconds!r} must be > 0 or None")
        if not 0.0 < kept_share <= 1.0:
            raise ValueError(f"kept_share={kept_share!r} must be in (0, 1]")
        if min_episodes > max_episodes:
            raise ValueError(f"min_episodes={min_episodes} is above max_episodes={max_episodes}: no round could ever run; lower it")
        if not 0.0 <= ema_decay < 1.0:
            raise ValueError(f"ema_decay={ema_decay!r} must be in [0, 1)")
        self.model = trainable_video_model(video_model)
        self.every, self.steps, self.seconds, self.max_episodes, self.min_episodes = every, steps, seconds, max_episodes, min_episodes
        self.batch_size, self.kept_share, self.first_frame_prob = batch_size, kept_share, first_frame_prob
        self.demos = [self._as_episode(ep.frames, ep.task, ep.task_text) for ep in demos or ()]
        #: the successful episodes kept (uint8 frames at the model's size), oldest first
        self.episodes: collections.deque[ExpertEpisode] = collections.deque(maxlen=max_episodes)
        net = self.model.net
        self.optimizer = torch.optim.Adam(net.parameters(), lr=lr, betas=(0.9, 0.99))
        self.ema = _NetEMA(net, ema_decay)
        self.generator = torch.Generator().manual_seed(seed)
        device = self.model.loss_weight.device
        self.scaler = grad_scaler(device, resolve_autocast_dtype(self.model.precision, device))
        # the weights the optimiser moves (the model itself holds their EMA while it plans)
        self._train_weights = {k: v.detach().clone() for k, v in net.state_dict().items()}
        #: video-guided episodes seen, successes kept in all, rounds and gradient steps done
        self.seen = self.kept = self.rounds = self.total_steps = 0

    def _as_episode(self, frames: torch.Tensor, task: str, task_text: str) -> ExpertEpisode:
        if frames.dtype != torch.uint8 or frames.ndim != 4:
            raise ValueError(f"episode frames must be uint8 [T, 3, H, W], got {frames.dtype} {tuple(frames.shape)}")
        # a copy: frames read from a memmap buffer would change when its slots are reused
        return ExpertEpisode(resize_frames(frames.cpu(), self.model.image_size).clone(), task, task_text)

    def observe(self, frames: torch.Tensor, success: bool, task_text: str, success_step: int | None = None) -> dict[str, float] | None:
        """One finished video-guided episode: its uint8 ``[T, 3, H, W]`` frames are kept when ``success``, up to the
        frame where it first succeeded (``success_step``: the step whose next observation succeeded; kept as the last
        frame, as a demo ends there); every ``every`` episodes a round of fine-tuning runs (once ``min_episodes`` are
        kept). Returns the round's stats, or ``None``."""
        self.seen += 1
        if success:
            if success_step is not None and success_step >= 0:
                frames = frames[: success_step + 2]  # frames[k + 1] is the observation after step k: the success frame
            self.episodes.append(self._as_episode(frames, task_text, task_text))
            self.kept += 1
        if self.seen % self.every:
            return None
        if len(self.episodes) < self.min_episodes:
            logger.info("video refinement: %d successful video-guided episodes kept after %d (a round needs %d): no round",
                        len(self.episodes), self.seen, self.min_episodes)
            return None
        return self.refine()

    def _clips(self):
        """A batch of clips: ``kept_share`` of it from the kept episodes, the rest from the demos (when given)."""
        n_kept = self.batch_size if not self.demos else max(1, round(self.kept_share * self.batch_size))
        parts = [sample_clips(list(self.episodes), n_kept, self.model.num_frames, first_frame_prob=self.first_frame_prob,
                              generator=self.generator)]
        if self.batch_size > n_kept:
            parts.append(sample_clips(self.demos, self.batch_size - n_kept, self.model.num_frames,
                                      first_frame_prob=self.first_frame_prob, generator=self.generator))
        start, frames = torch.cat([p[0] for p in parts]), torch.cat([p[1] for p in parts])
        return start, frames, [t for p in parts for t in p[2]]

    def refine(self) -> dict[str, float]:
        """A round of fine-tuning now (``steps`` steps or ``seconds``), then the EMA weights copied into the model."""
        net, tic, losses = self.model.net, time.perf_counter(), []
        planning = {k: v.detach().clone() for k, v in net.state_dict().items()}
        net.load_state_dict(self._train_weights)
        net.requires_grad_(True)
        self.model.train()
        try:
            while len(losses) < self.steps and (self.seconds is None or time.perf_counter() - tic < self.seconds):
                start, frames, tasks = self._clips()
                losses.append(_train_step(self.model, self.ema, self.optimizer, frames, start, tasks, None, self.scaler))
        except BaseException:
            net.load_state_dict(planning)  # an interrupted round plans as before it
            raise
        finally:
            self.model.eval()
        self._train_weights = {k: v.detach().clone() for k, v in net.state_dict().items()}
        self.ema.average.copy_to(net.parameters())  # the next plans come from the averaged weights
        self.rounds += 1
        self.total_steps += len(losses)
        stats = {"refine/loss": sum(losses) / len(losses), "refine/steps": len(losses), "refine/clips": len(losses) * self.batch_size,
                 "refine/episodes": len(self.episodes), "refine/rounds": self.rounds, "time/refine_s": time.perf_counter() - tic}
        logger.info("video refinement round %d: %d steps on %d kept episodes (%d demos), loss %.4f, %.0f s", self.rounds, len(losses),
                    len(self.episodes), len(self.demos), stats["refine/loss"], stats["time/refine_s"])
        return stats

    # -- the trainer's side ---------------------------------------------------------------------
    @staticmethod
    def video_counts(collector) -> dict[str, int]:
        """Video-guided episodes per task so far (taken before a collection, for :meth:`observe_collection`)."""
        return {task: modes["video"].episodes for task, modes in collector.stats.items()}

    def observe_collection(self, collector, buffer, before: Mapping[str, int]) -> dict[str, float]:
        """Observes the video-guided episodes ``collector`` finished since ``before`` (:meth:`video_counts`): their
        frames read back from ``buffer``'s video pool (stored in collection order), their success from the collector's
        stats. Returns the stats of the rounds that ran (``{}`` when none)."""
        new = {task: modes["video"].episodes - before.get(task, 0) for task, modes in collector.stats.items()}
        if not sum(new.values()):
            return {}
        writer = buffer.pools["video"]
        stored = list(writer.episodes)[-sum(new.values()):]  # [uid, start, length, task id], oldest first
        # per task, oldest first: (success, the step of its first success: -1 none, None not recorded) of each new episode
        episodes = {task: self._recent(collector, task, n) for task, n in new.items()}
        stats: dict[str, float] = {}
        for _, start, length, task_id in stored:
            task = buffer.tasks[task_id]
            if not episodes.get(task):
                continue  # evicted or not of this collection
            frames = writer.frames[torch.arange(start, start + length)].get("pixels")
            success, step = episodes[task].pop(0)
            stats.update(self.observe(frames, success, task, step) or {})
        return stats

    @staticmethod
    def _recent(collector, task: str, n: int) -> list[tuple[bool, int | None]]:
        """The last ``n`` video-guided episodes of ``task``: success from the collector's stats, first-success step from
        its ``success_steps`` (recorded as each was stored, not kept in checkpoints: ``None`` where it has none)."""
        if not n:
            return []
        flags = [s for _, s in collector.stats[task]["video"].history[-n:]]
        steps = list(collector.success_steps[task])[-n:]
        return list(zip(flags, [None] * (len(flags) - len(steps)) + steps))

    # -- checkpoints ----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything a resumed run needs: the kept episodes, both weight sets, optimiser, EMA, clip generator, counts."""
        return {
            "episodes": [{"frames": ep.frames, "task": ep.task, "task_text": ep.task_text} for ep in self.episodes],
            "planning": self.model.net.state_dict(),
            "train_weights": self._train_weights,
            "optimizer": self.optimizer.state_dict(),
            "grad_scaler": self.scaler.state_dict(),
            "ema": self.ema.average.state_dict(),
            "generator": self.generator.get_state(),
            "counts": [self.seen, self.kept, self.rounds, self.total_steps],
        }

    def load_state_dict(self, state: Mapping) -> None:
        self.episodes.clear()
        self.episodes.extend(ExpertEpisode(e["frames"], e["task"], e["task_text"]) for e in state["episodes"])
        self.model.net.load_state_dict(state["planning"])
        device = self.model.loss_weight.device
        self._train_weights = {k: v.to(device) for k, v in state["train_weights"].items()}
        self.optimizer.load_state_dict(state["optimizer"])
        if state.get("grad_scaler") and self.scaler.is_enabled():
            self.scaler.load_state_dict(state["grad_scaler"])
        self.ema.average.load_state_dict(dict(state["ema"]))
        self.ema.average.to(device=device)
        self.generator.set_state(state["generator"])
        self.seen, self.kept, self.rounds, self.total_steps = (int(v) for v in state["counts"])


def save_refined_video_model(refiner_state: Mapping, base_checkpoint: str | Path, path: str | Path) -> Path:
    """Writes a video model checkpoint holding a run's refined weights, for everything that takes one
    (:func:`~torchrl_vg.video.training.load_video_model`, ``video=<path>``, ``bench/video_quality.py``): the base model's
    checkpoint (the one the run started from) with its EMA weights replaced by the refiner's planning weights and its
    training weights by the refiner's; ``refined`` records the rounds, steps and kept episodes.

    Args:
        refiner_state: :meth:`VideoModelRefiner.state_dict` (a trainer checkpoint's ``"refiner"``).
        base_checkpoint: the video model checkpoint the run refined.
        path: where to write it.

    Examples:
        >>> import tempfile, torch
        >>> from pathlib import Path
        >>> from torchrl_vg.modules import PolicyEMA
        >>> from torchrl_vg.video.training import load_video_model, save_video_model
        >>> text = lambda texts: torch.ones(len(texts), 1, 384)
        >>> model = AVDCVideoModel("tiny", image_size=8, num_frames=2, text_encoder=text)
        >>> folder = Path(tempfile.mkdtemp())
        >>> save_video_model(model, PolicyEMA(model), torch.optim.Adam(model.parameters()), 0, folder / "base.pt")
        >>> refiner = VideoModelRefiner(model, every=1, steps=2, batch_size=2, min_episodes=1)
        >>> _ = refiner.observe(torch.randint(0, 255, (5, 3, 8, 8), dtype=torch.uint8), True, "open the door")
        >>> refined = load_video_model(save_refined_video_model(refiner.state_dict(), folder / "base.pt", folder / "refined.pt"), text_encoder=text)
        >>> all(torch.equal(a, b) for a, b in zip(refined.net.state_dict().values(), model.net.state_dict().values()))
        True
    """
    ckpt = torch.load(Path(base_checkpoint), map_location="cpu", weights_only=True)
    if not (isinstance(ckpt, dict) and "ema" in ckpt and "model" in ckpt):
        raise ValueError(f"{base_checkpoint} is not a torchrl_vg video model checkpoint (no 'ema' / 'model' weights); give the one the run refined")
    for key, weights in (("ema", refiner_state["planning"]), ("model", refiner_state["train_weights"])):
        missing = [k for k in weights if f"net.{k}" not in ckpt[key]]
        if missing:
            raise ValueError(f"the refined weights do not fit {base_checkpoint} (e.g. net.{missing[0]} is not in it); give the checkpoint the run refined")
        ckpt[key] = {**ckpt[key], **{f"net.{k}": v.cpu() for k, v in weights.items()}}
    seen, kept, rounds, steps = (int(v) for v in refiner_state["counts"])
    ckpt["refined"] = {"from": str(base_checkpoint), "episodes_seen": seen, "successes_kept": kept, "rounds": rounds, "steps": steps}
    ckpt.pop("optimizer", None)  # the base's optimiser state belongs to its own training, not to these weights
    path = Path(path)
    torch.save(ckpt, path)
    logger.info("refined video model (%d rounds, %d steps, %d successes kept): %s", rounds, steps, kept, path)
    return path

