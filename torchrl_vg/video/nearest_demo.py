"""A retrieval video model: the plan of the demo frame nearest to the start frame.

A non-parametric video model of the same action-free demos the diffusion model trains on: for a start
frame it finds the most similar frame of any demo of the task (pixel distance at a low resolution)
and returns that demo's frames from there to its success, spaced as :func:`~torchrl_vg.expert_episode.episode_keyframes` spaces a
training clip. Its plans are real frames, sharp, and of the nearest layout seen, never of the start's
own: it sits between the oracle (the exact layout, from the simulator) and a generative model (any
layout, blurred by too little training), and needs no training. Use it to check that a task can be
grounded from demo-quality plans before spending GPU hours on a video model, or as a CPU baseline.

Written by hand: neither torchrl nor diffusers has a frame-retrieval planner; the search is an
exact chunked squared distance over uint8 keys, so the index stays uint8 (no float copy of the demos).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import torch
import torch.nn.functional as F

from torchrl_vg.expert_episode import ExpertEpisode, episode_keyframes
from torchrl_vg.video_model import VideoModel


def _keys(frames: torch.Tensor, key_size: int) -> torch.Tensor:
    """uint8 ``[N, 3 * key_size**2]`` search keys of uint8 frames ``[N, 3, H, W]`` (area downsampling)."""
    small = F.interpolate(frames.float(), size=(key_size, key_size), mode="area")
    return small.round().clamp_(0, 255).to(torch.uint8).flatten(1)


class NearestDemoVideoModel(VideoModel):
    """Plans by retrieval: the nearest demo frame's continuation to its demo's success.

    Args:
        demos: the action-free demos (:func:`~torchrl_vg.data.record_expert_episodes` or
            :func:`~torchrl_vg.data.load_expert_episodes`), of one task or several; each start frame
            is matched only against the demos whose ``task_text`` is its task string.

    Keyword Args:
        num_frames: frames per plan (7).
        key_size: the side of the downsampled frames compared (32: 3 KiB of index per demo frame).
        frame_stride: index every ``frame_stride``-th frame of each demo (1: all; larger: a smaller
            index and coarser matches); the last frame is always indexed.

    Raises:
        ValueError: no demos, demos of different image sizes, or bad options (the message names them).

    Examples:
        >>> import torch
        >>> from torchrl_vg.data.demos import ExpertEpisode
        >>> ramp = torch.arange(0, 250, 25, dtype=torch.uint8).view(10, 1, 1, 1).expand(10, 3, 8, 8).contiguous()
        >>> model = NearestDemoVideoModel([ExpertEpisode(ramp, "t", "open the door")], num_frames=3, key_size=4)
        >>> start = torch.full((1, 3, 8, 8), 101, dtype=torch.uint8)   # nearest: the frame of value 100
        >>> model.generate(start, ["open the door"])[0, :, 0, 0, 0].tolist()
        [150, 175, 225]
        >>> model.last_match
        [(0, 4)]
    """

    def __init__(self, demos: Iterable[ExpertEpisode], *, num_frames: int = 7, key_size: int = 32, frame_stride: int = 1) -> None:
        if not (isinstance(num_frames, int) and num_frames >= 1):
            raise ValueError(f"num_frames={num_frames!r} must be a positive int")
        if not (isinstance(key_size, int) and key_size >= 1):
            raise ValueError(f"key_size={key_size!r} must be a positive int")
        if not (isinstance(frame_stride, int) and frame_stride >= 1):
            raise ValueError(f"frame_stride={frame_stride!r} must be a positive int")
        self.episodes: list[ExpertEpisode] = list(demos)
        if not self.episodes:
            raise ValueError("no demo episodes to retrieve plans from: record some with record_expert_episodes")
        self.image_size = tuple(self.episodes[0].frames.shape[-2:])
        self.num_frames, self.key_size = num_frames, key_size
        keys_by_text: dict[str, list[torch.Tensor]] = {}
        norms_by_text: dict[str, list[torch.Tensor]] = {}
        where_by_text: dict[str, list[torch.Tensor]] = {}
        for index, ep in enumerate(self.episodes):
            if tuple(ep.frames.shape[-2:]) != self.image_size:
                raise ValueError(
                    f"demo {index} ({ep.task}) is {tuple(ep.frames.shape[-2:])} pixels but demo 0 is {self.image_size}: "
                    "record all demos at one image_size"
                )
            t = torch.arange(0, len(ep), frame_stride)
            if t[-1] != len(ep) - 1:
                t = torch.cat([t, torch.tensor([len(ep) - 1])])
            keys = _keys(ep.frames[t], key_size)
            keys_by_text.setdefault(ep.task_text, []).append(keys)
            norms_by_text.setdefault(ep.task_text, []).append(keys.double().square().sum(1))  # per demo: no float copy of the index
            where_by_text.setdefault(ep.task_text, []).append(torch.stack([torch.full_like(t, index), t], dim=1))
        #: per task text: uint8 search keys ``[N, 3 * key_size**2]`` and their ``(episode, frame)`` ``[N, 2]``
        self.index = {text: (torch.cat(keys_by_text[text]), torch.cat(where_by_text[text])) for text in keys_by_text}
        self._key_norms = {text: torch.cat(norms) for text, norms in norms_by_text.items()}  # |k|^2, float64 [N]
        #: the ``(episode index, frame)`` each plan of the last call continues from
        self.last_match: list[tuple[int, int]] = []

    def nearest(
        self, pixels: torch.Tensor, task: str, *, exclude: Sequence[int] | None = None, chunk: int = 2048
    ) -> list[tuple[int, int]]:
        """``(episode index, frame)`` of the demo frame of ``task`` nearest to each uint8 frame of ``[B, 3, H, W]``.

        ``exclude``: one episode index per frame whose frames it may not match (e.g. its own demo,
        for leave-one-out plans); ``-1`` excludes none.
        """
        if task not in self.index:
            raise ValueError(f"no demos of task {task!r}: this model has demos of {sorted(self.index)}; record demos of that task")
        (keys, where), key_norms = self.index[task], self._key_norms[task]
        if exclude is not None and len(exclude) != pixels.shape[0]:
            raise ValueError(f"exclude has {len(exclude)} episode indices for {pixels.shape[0]} frames: give one per frame (-1: none)")
        queries = _keys(pixels.cpu(), self.key_size).double()  # the index lives on the CPU
        query_norms = queries.square().sum(1, keepdim=True)
        banned = None if exclude is None else torch.as_tensor(list(exclude), dtype=torch.long)[:, None]
        best_dist = torch.full((queries.shape[0],), float("inf"), dtype=torch.float64)
        best = torch.zeros(queries.shape[0], dtype=torch.long)
        for lo in range(0, keys.shape[0], chunk):  # chunked: never a float copy of the whole index
            block = keys[lo : lo + chunk].double()
            # |k - q|^2 as |k|^2 - 2 k.q + |q|^2 in float64: with uint8 keys every term and partial
            # sum is an integer below 2^53, so the distances are exact (no near-tie blurred by
            # cancellation) and the search is one matrix product per chunk for the whole batch
            dist = key_norms[lo : lo + chunk][None] - 2 * queries @ block.T + query_norms
            if banned is not None:
                dist.masked_fill_(where[lo : lo + chunk, 0][None] == banned, float("inf"))
            value, arg = dist.min(1)
            better = value < best_dist
            best_dist[better], best[better] = value[better], lo + arg[better]
        if bool(torch.isinf(best_dist).any()):
            raise ValueError(f"no demo of task {task!r} is left to match once its excluded episodes are left out: record more demos")
        return [(int(where[i, 0]), int(where[i, 1])) for i in best]

    def generate(
        self,
        pixels: torch.Tensor,
        tasks: Sequence[str],
        *,
        num_frames: int | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """The nearest demo frame's plan for each start frame (deterministic: ``generator`` is unused)."""
        self.check_inputs(pixels, tasks)
        if tuple(pixels.shape[-2:]) != self.image_size:
            raise ValueError(
                f"start frames are {tuple(pixels.shape[-2:])} pixels but the demos are {self.image_size}: "
                "record the demos at the env's image_size"
            )
        n = num_frames or self.num_frames
        matches: list[tuple[int, int] | None] = [None] * len(tasks)
        for task in dict.fromkeys(tasks):  # one search per task text for all its start frames
            rows = [i for i, t in enumerate(tasks) if t == task]
            for i, match in zip(rows, self.nearest(pixels[rows], task)):
                matches[i] = match
        self.last_match = matches
        return torch.stack([episode_keyframes(self.episodes[e], n, t)[1:] for e, t in self.last_match])
