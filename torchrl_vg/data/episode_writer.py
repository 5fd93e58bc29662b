"""Whole episodes into a TorchRL replay storage, evicted oldest episode first.

The writer of :class:`~torchrl_vg.data.HindsightReplayBuffer`'s pools: TorchRL's ``RoundRobinWriter``
is FIFO by frames, which would cut the oldest episode in two; hindsight slices must never cross
an episode's start.
"""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Storage, Writer

from torchrl_vg import keys


class EpisodeWriter(Writer):
    """A TorchRL ``Writer`` of whole episodes, FIFO by episodes rather than by frames.

    Each :meth:`extend` writes one episode (a TensorDict of its frames with ``"pixels"``,
    ``"action"``, ``"episode"`` and ``"task_id"``) contiguously in a ring of slots, never wrapping
    around the ring's end: its pixels go to the ``frames`` storage, the rest to the storage the
    writer is registered to (the index storage that the ``SliceSampler`` reads). When the pool holds
    ``capacity_episodes`` episodes, or the next one would overlap the oldest, the oldest *whole*
    episode goes: its index slots get unique negative ids, runs of one frame that ``SliceSampler``
    never draws. TorchRL's ``RoundRobinWriter`` is FIFO by frames, which would cut episodes.

    Args:
        capacity_episodes: episodes kept.
        max_episode_frames: the most frames (steps + 1) of an episode; the ring holds
            ``capacity_episodes + 1`` of them, so that the gap left when an episode does not fit
            before the ring's end never forces an extra eviction.

    Keyword Args:
        frames: the storage of the pixels, ``capacity_frames`` slots.
        min_frames: episodes with fewer frames are kept but counted as not sampleable.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, ReplayBuffer, SliceSampler
        >>> writer = EpisodeWriter(2, 5, frames=LazyTensorStorage(15))
        >>> pool = ReplayBuffer(storage=LazyTensorStorage(15), writer=writer,
        ...                     sampler=SliceSampler(slice_len=3, traj_key="episode", strict_length=True, truncated_key=None))
        >>> def episode(uid, n):
        ...     return TensorDict({"pixels": torch.zeros(n, 3, 2, 2, dtype=torch.uint8), "action": torch.zeros(n, 1),
        ...                        "episode": torch.full((n,), uid), "task_id": torch.zeros(n, dtype=torch.long)}, [n])
        >>> for uid in range(3):
        ...     _ = pool.extend(episode(uid, 5))
        >>> [e[0] for e in writer.episodes], writer.n_evicted  # uid, start, length, task id
        ([1, 2], 1)
    """

    def __init__(self, capacity_episodes: int, max_episode_frames: int, *, frames: Storage, min_frames: int = 1) -> None:
        super().__init__()
        self.capacity_episodes = capacity_episodes
        self.max_episode_frames = max_episode_frames
        self.capacity_frames = (capacity_episodes + 1) * max_episode_frames
        self.frames = frames
        self.min_frames = min_frames
        self._empty()

    @property
    def index(self) -> Storage:
        """The index storage (episode ids, actions, task ids) that the sampler reads."""
        return self._storage

    def register_storage(self, storage: Storage) -> None:
        for name, s in (("index", storage), ("frames", self.frames)):
            if s.max_size != self.capacity_frames:
                raise ValueError(f"the {name} storage holds {s.max_size} slots; this writer needs "
                                 f"(capacity_episodes + 1) * max_episode_frames = {self.capacity_frames}")
        super().register_storage(storage)

    def add(self, data: Any) -> int:
        raise NotImplementedError("EpisodeWriter stores whole episodes: extend() with the frames of one episode")

    def extend(self, data: TensorDictBase) -> torch.Tensor:
        length = data.shape[0]
        if length > self.max_episode_frames:
            raise ValueError(f"an episode of {length} frames is longer than max_episode_frames={self.max_episode_frames}")
        if self.cursor + length > self.capacity_frames:
            self.cursor = 0
        while len(self.episodes) >= self.capacity_episodes:
            self._evict_oldest()
        while self.episodes and self._overlaps(self.episodes[0], self.cursor, length):
            self._evict_oldest()
        if len(self._storage) == 0:
            # Every slot starts dead: lazily allocated slots hold arbitrary values (often zeros,
            # which would read as one long episode 0), and SliceSampler looks at all of them.
            every = torch.arange(self.capacity_frames)
            dead = data.exclude(keys.PIXELS)[:1].expand(self.capacity_frames).clone().zero_()
            dead.set(keys.EPISODE, -(every + 1))
            dead.get(keys.TASK_ID).fill_(-1)
            self._storage.set(every, dead)
        slots = torch.arange(self.cursor, self.cursor + length)
        self.frames.set(slots, data.select(keys.PIXELS))
        self._storage.set(slots, data.exclude(keys.PIXELS))
        self.episodes.append([int(data.get(keys.EPISODE)[0]), self.cursor, length, int(data.get(keys.TASK_ID)[0])])
        self.cursor += length
        self.n_added += 1
        self.n_sampleable += int(length >= self.min_frames)
        return slots

    @staticmethod
    def _overlaps(episode: list[int], start: int, length: int) -> bool:
        return episode[1] < start + length and episode[1] + episode[2] > start

    def _evict_oldest(self) -> None:
        _, start, length, _ = self.episodes.popleft()
        slots = torch.arange(start, start + length)
        self._storage.set(slots, TensorDict({keys.EPISODE: -(slots + 1)}, [length]))
        self.n_evicted += 1
        self.n_sampleable -= int(length >= self.min_frames)

    def _empty(self, empty_write_count: bool = True) -> None:
        self.episodes: deque[list[int]] = deque()
        self.cursor = self.n_added = self.n_evicted = self.n_sampleable = 0

    # -- checkpointing (ReplayBuffer.state_dict / dumps call these) --------------------------------
    def _counters(self) -> dict[str, Any]:
        return {"episodes": [list(e) for e in self.episodes], "cursor": self.cursor, "n_added": self.n_added, "n_evicted": self.n_evicted}

    def _set_counters(self, state: Mapping) -> None:
        self.episodes = deque([int(v) for v in e] for e in state["episodes"])
        self.cursor, self.n_added, self.n_evicted = int(state["cursor"]), int(state["n_added"]), int(state["n_evicted"])
        self.n_sampleable = sum(1 for e in self.episodes if e[2] >= self.min_frames)

    def state_dict(self) -> dict[str, Any]:
        return {**self._counters(), "frames": self.frames.state_dict() if self.frames.initialized else None}

    def load_state_dict(self, state_dict: Mapping) -> None:
        if state_dict["frames"] is not None:
            self.frames.load_state_dict(state_dict["frames"])
        self._set_counters(state_dict)

    def dumps(self, path) -> None:
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        if self.frames.initialized:
            self.frames.dumps(path / "frames")
        (path / "episodes.json").write_text(json.dumps(self._counters()))

    def loads(self, path) -> None:
        path = Path(path)
        if (path / "frames").exists():
            self.frames.loads(path / "frames")
        self._set_counters(json.loads((path / "episodes.json").read_text()))
