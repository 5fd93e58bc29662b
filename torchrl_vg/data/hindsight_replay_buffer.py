"""The hindsight-relabelling episode replay buffer of the paper.

Everything the robot saw is stored as whole episodes, and training relabels in hindsight: a slice
``(x_t, a_t .. a_{t+h-1}, x_{t+h})`` teaches "to get from x_t to x_{t+h}, do these actions", whatever
goal was used when the episode was collected.

Layout (one pool; the paper's release keeps two, random and video-guided)::

    frames storage (uint8, memory or memmap)   x_0  x_1  ...  x_T   | next episode ...
    index storage  (small, in memory)          e,a0 e,a1 ... e,pad  | (e = episode id)
                                               |---- slice of h + 1 frames ----|
                                               x_t = start, x_{t+h} = goal, a_t..a_{t+h-1}

An episode of T steps is stored as its T + 1 observations; the action stored with frame t is a_t
(the last frame carries a zero pad that is never read). TorchRL's ``SliceSampler`` draws slices of
``h + 1`` consecutive frames of one episode (``strict_length``: shorter episodes are never drawn)
from the small index storage only, and just the two frames a sample needs are read from the frames
storage. Why two storages: ``SliceSampler.sample`` reads every key of the storage at the sampled
indices, which on the pixel storage would copy ``h + 1`` images per slice (~100 ms a batch at
128x128) instead of 2.

Why the episode bookkeeping is ours: TorchRL's storages and writers are FIFO by frames, which cuts
episodes; here the oldest *whole* episode goes when a pool is over capacity. Episodes are written
contiguously in a ring (never wrapping around its end); an evicted episode's index slots get unique
negative ids, so that they form runs of one frame that ``SliceSampler`` never draws.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, SliceSampler

from torchrl_vg import keys

logger = logging.getLogger(__name__)

Source = Literal["random", "video"]
_EPISODE_FIELDS = 5  # uid, start, length, task id, source id
_SOURCES = ("random", "video")


def _bytes_per_slot(storage) -> int:
    if not storage.initialized or len(storage) == 0:
        return 0
    written = storage[:]
    return sum(t.numel() * t.element_size() for t in written.values(True, True)) // written.shape[0]


def _per_pool(value: int | Mapping[str, int], names: tuple[str, ...], arg: str, what: str, minimum: int, rule: str) -> dict[str, int]:
    """One int for every pool, or a dict that gives each pool its own (checked against ``minimum``)."""
    if isinstance(value, Mapping):
        if set(value) != set(names):
            raise ValueError(f"{arg}={dict(value)!r} must give {what} per pool {names}")
        values = {n: value[n] for n in names}
    else:
        values = {n: value for n in names}
    for name, v in values.items():
        if not (isinstance(v, int) and v >= minimum):
            raise ValueError(f"{arg} for pool {name!r} is {v!r}; it must be {rule}")
    return values


class _EpisodePool:
    """One FIFO pool of whole episodes: a frames storage and an index storage with shared slots."""

    def __init__(
        self,
        name: str,
        capacity_episodes: int,
        *,
        max_episode_frames: int,
        horizon: int,
        storage: str,
        path: Path | None,
        generator: torch.Generator,
    ) -> None:
        self.name = name
        self.capacity_episodes = capacity_episodes
        self.max_episode_frames = max_episode_frames
        # One spare episode of slots: the gap left when a new episode does not fit before the ring's
        # end never forces an extra eviction.
        self.capacity_frames = (capacity_episodes + 1) * max_episode_frames
        if storage == "memmap":
            self.frames = LazyMemmapStorage(self.capacity_frames, scratch_dir=path / name if path else None)
        else:
            self.frames = LazyTensorStorage(self.capacity_frames)
        self.index = LazyTensorStorage(self.capacity_frames)
        self.horizon = horizon
        self.sampler = SliceSampler(
            slice_len=horizon + 1,
            traj_key=keys.EPISODE,
            strict_length=True,
            cache_values=True,
            truncated_key=None,
        )
        # TorchRL's ReplayBuffer.set_rng does the same: seeded, resumable slice draws.
        self.sampler._rng = generator
        self.episodes: deque[list[int]] = deque()
        self.cursor = 0
        self.n_added = 0
        self.n_evicted = 0

    # -- writing -------------------------------------------------------------------------------
    def add(self, uid: int, pixels: torch.Tensor, actions: torch.Tensor, task_id: int, source: int) -> None:
        length = pixels.shape[0]
        if self.cursor + length > self.capacity_frames:
            self.cursor = 0
        while len(self.episodes) >= self.capacity_episodes:
            self._evict_oldest()
        while self.episodes and self._overlaps(self.episodes[0], self.cursor, length):
            self._evict_oldest()
        if not self.index.initialized:
            # Every slot starts dead: lazily allocated slots hold arbitrary values (often zeros,
            # which would read as one long episode 0), and SliceSampler looks at all of them.
            every = torch.arange(self.capacity_frames)
            self.index.set(every, self._index_row(-(every + 1), actions.new_zeros(self.capacity_frames, actions.shape[-1]), -1))
        slots = torch.arange(self.cursor, self.cursor + length)
        self.frames.set(slots, TensorDict({keys.PIXELS: pixels}, [length]))
        padded = torch.cat([actions, actions.new_zeros(1, actions.shape[-1])])
        self.index.set(slots, self._index_row(torch.full((length,), uid, dtype=torch.int64), padded, task_id))
        self.sampler.extend(slots)  # clears the sampler's cached trajectory boundaries
        self.episodes.append([uid, self.cursor, length, task_id, source])
        self.cursor += length
        self.n_added += 1

    @staticmethod
    def _index_row(episode: torch.Tensor, actions: torch.Tensor, task_id: int) -> TensorDict:
        n = episode.shape[0]
        return TensorDict(
            {keys.EPISODE: episode, keys.ACTION: actions, keys.TASK_ID: torch.full((n,), task_id, dtype=torch.int64)},
            [n],
        )

    @staticmethod
    def _overlaps(episode: list[int], start: int, length: int) -> bool:
        return episode[1] < start + length and episode[1] + episode[2] > start

    def _evict_oldest(self) -> None:
        _, start, length, _, _ = self.episodes.popleft()
        slots = torch.arange(start, start + length)
        self.index.set(slots, TensorDict({keys.EPISODE: -(slots + 1)}, [length]))
        self.sampler.extend(slots)
        self.n_evicted += 1

    # -- reading -------------------------------------------------------------------------------
    @property
    def n_sampleable(self) -> int:
        return sum(1 for e in self.episodes if e[2] >= self.horizon + 1)

    def sample(self, n: int) -> TensorDict:
        flat, _ = self.sampler.sample(self.index, n * (self.horizon + 1))
        slots = (flat[0] if isinstance(flat, tuple) else flat).view(n, self.horizon + 1)
        index = self.index[:]
        pixels = self.frames[:].get(keys.PIXELS)
        start, goal = slots[:, 0], slots[:, self.horizon]
        return TensorDict(
            {
                keys.PIXELS: pixels[start],
                keys.GOAL_PIXELS: pixels[goal],
                keys.ACTION_CHUNK: index.get(keys.ACTION)[slots[:, : self.horizon]],
                keys.TASK_ID: index.get(keys.TASK_ID)[start],
                keys.EPISODE: index.get(keys.EPISODE)[start],
            },
            [n],
        )

    def stats(self) -> dict[str, int]:
        lengths = [e[2] for e in self.episodes]
        return {
            "episodes": len(lengths),
            "frames": sum(lengths),
            "sampleable_episodes": self.n_sampleable,
            "too_short_episodes": len(lengths) - self.n_sampleable,
            "evicted_episodes": self.n_evicted,
            # TorchRL's lazy storages allocate every slot at the first write (memmap: on disk).
            "bytes_per_frame": _bytes_per_slot(self.frames) + _bytes_per_slot(self.index),
            "bytes": (_bytes_per_slot(self.frames) + _bytes_per_slot(self.index)) * self.capacity_frames,
            "capacity_frames": self.capacity_frames,
        }

    # -- checkpointing -------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            "frames": self.frames.state_dict(),
            "index": self.index.state_dict(),
            "episodes": torch.tensor(list(self.episodes), dtype=torch.int64).reshape(-1, _EPISODE_FIELDS),
            "counters": torch.tensor([self.cursor, self.n_added, self.n_evicted]),
        }

    def load_state_dict(self, state: Mapping) -> None:
        if state["frames"].get("initialized"):
            self.frames.load_state_dict(state["frames"])
            self.index.load_state_dict(state["index"])
        self.episodes = deque(row.tolist() for row in state["episodes"])
        self.cursor, self.n_added, self.n_evicted = (int(v) for v in state["counters"])
        self.sampler.extend(torch.arange(0))


class HindsightReplayBuffer:
    """Whole episodes in, hindsight-relabelled ``(x_t, a_{t:t+h}, x_{t+h})`` slices out.

    Args:
        capacity_episodes: episodes kept per pool (FIFO by whole episodes); an int, or a dict
            ``{"random": n, "video": m}`` when ``random_fraction`` is set.

    Keyword Args:
        horizon: ``h``, the chunk length: the goal is the frame exactly ``h`` steps after the start.
        batch_size: slices per :meth:`sample`.
        storage: ``"memory"`` or ``"memmap"`` (frames on disk under ``path``, for buffers larger
            than RAM); the small index storage always lives in memory.
        path: folder of the memmap files (a temporary folder if ``None``).
        random_fraction: ``None`` keeps one pool; a float keeps a ``"random"`` and a ``"video"``
            pool and draws each batch item from the random pool with this probability (0.3 in the
            paper's release). When one pool has nothing to sample, the other serves the whole batch.
        max_episode_steps: the longest episode accepted (its frames size the storages); an int, or
            a dict per pool like ``capacity_episodes`` (video-guided episodes follow a whole plan
            and are longer than the random ones: ``{"random": 120, "video": 336}``).
        seed: seeds the pool choice and the slice draws.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> T = 20
        >>> steps = TensorDict({
        ...     "pixels": torch.arange(T).view(T, 1, 1, 1).expand(T, 3, 8, 8).to(torch.uint8),
        ...     "action": torch.arange(T).float().view(T, 1).expand(T, 2).contiguous(),
        ...     ("next", "pixels"): torch.arange(1, T + 1).view(T, 1, 1, 1).expand(T, 3, 8, 8).to(torch.uint8),
        ...     ("next", "done"): (torch.arange(T) == T - 1).view(T, 1),
        ... }, [T])
        >>> rb = HindsightReplayBuffer(10, horizon=4, batch_size=5, max_episode_steps=T, seed=0)
        >>> rb.extend(steps, task="reach-v3")
        1
        >>> batch = rb.sample()
        >>> batch["pixels"].shape, batch["action_chunk"].shape
        (torch.Size([5, 3, 8, 8]), torch.Size([5, 4, 2]))
        >>> bool(((batch["goal_pixels"] - batch["pixels"]).float() == 4).all())
        True
    """

    def __init__(
        self,
        capacity_episodes: int | Mapping[str, int],
        *,
        horizon: int = 16,
        batch_size: int = 64,
        storage: Literal["memory", "memmap"] = "memory",
        path: str | Path | None = None,
        random_fraction: float | None = None,
        max_episode_steps: int | Mapping[str, int] = 120,
        seed: int | None = None,
    ) -> None:
        if not (isinstance(horizon, int) and horizon >= 1):
            raise ValueError(f"horizon={horizon!r} must be a positive int")
        if not (isinstance(batch_size, int) and batch_size >= 1):
            raise ValueError(f"batch_size={batch_size!r} must be a positive int")
        if storage not in ("memory", "memmap"):
            raise ValueError(f"storage={storage!r} must be 'memory' or 'memmap'")
        if random_fraction is not None and not (0.0 <= random_fraction <= 1.0):
            raise ValueError(f"random_fraction={random_fraction!r} must be None or in [0, 1]")
        names = ("all",) if random_fraction is None else _SOURCES
        capacities = _per_pool(capacity_episodes, names, "capacity_episodes", "one capacity", 1, "a positive int")
        lengths = _per_pool(max_episode_steps, names, "max_episode_steps", "one length", horizon, f"an int >= horizon={horizon}")
        self.horizon, self.batch_size, self.random_fraction = horizon, batch_size, random_fraction
        #: the longest episode each pool accepts
        self.max_episode_steps = lengths
        self.generator = torch.Generator()
        if seed is None:
            self.generator.seed()
        else:
            self.generator.manual_seed(seed)
        root = Path(path) if path is not None else None
        self.pools = {
            name: _EpisodePool(
                name,
                cap,
                max_episode_frames=lengths[name] + 1,
                horizon=horizon,
                storage=storage,
                path=root,
                generator=self.generator,
            )
            for name, cap in capacities.items()
        }
        self.tasks: list[str] = []
        self._staged: dict[tuple, list[TensorDictBase]] = {}
        self._next_uid = 0
        self._warned_short = False
        self._image_shape: tuple[int, ...] | None = None
        self._action_dim: int | None = None

    # -- writing -------------------------------------------------------------------------------
    def extend(self, tensordict: TensorDictBase, *, source: Source | None = None, task: str | None = None) -> int:
        """Adds collected steps; returns how many episodes were completed and stored.

        ``tensordict`` holds steps with ``"pixels"``, ``"action"``, ``("next", "pixels")`` and
        ``("next", "done")``, shaped ``[T]`` or ``[B, T]`` (time last, as collectors and rollouts give
        them). With TorchRL's ``("collector", "traj_ids")`` the steps are grouped by trajectory;
        otherwise each row is a stream cut at ``done``. Unfinished episodes wait for the next call.

        Args:
            tensordict: the steps.

        Keyword Args:
            source: ``"random"`` or ``"video"``: the pool (required when ``random_fraction`` is set).
            task: the episode's task text or name, returned as an id by :meth:`sample`.
        """
        pool = self._pool_for(source)
        for name in (keys.PIXELS, keys.ACTION, ("next", keys.PIXELS), ("next", keys.DONE)):
            if name not in tensordict.keys(True):
                raise ValueError(f"extend() needs {name!r} in the collected steps; got keys {sorted(map(str, tensordict.keys(True, True)))}")
        if tensordict.ndim not in (1, 2):
            raise ValueError(f"extend() takes steps shaped [T] or [B, T], got batch size {tuple(tensordict.shape)}")
        task_id = self._task_id(task)
        td = tensordict.select(keys.PIXELS, keys.ACTION, ("next", keys.PIXELS), ("next", keys.DONE), keys.TRAJ_IDS, strict=False)
        rows = [td] if td.ndim == 1 else list(td.unbind(0))
        added = 0
        for row_index, row in enumerate(rows):
            if keys.TRAJ_IDS in row.keys(True):
                ids = row.get(keys.TRAJ_IDS).reshape(-1)
                groups = [(("traj", int(i)), row[ids == i]) for i in torch.unique_consecutive(ids)]
            else:
                groups = [(("stream", row_index), row)]
            for stream, steps in groups:
                added += self._add_steps((pool.name, task_id, *stream), steps, pool, task_id, source)
        return added

    def _add_steps(self, key: tuple, steps: TensorDictBase, pool: _EpisodePool, task_id: int, source) -> int:
        done = steps.get(("next", keys.DONE)).reshape(-1)
        ends = done.nonzero().reshape(-1).tolist()
        begin, added = 0, 0
        for end in ends:
            pieces = self._staged.pop(key, []) + [steps[begin : end + 1]]
            self._store(torch.cat(pieces) if len(pieces) > 1 else pieces[0], pool, task_id, source)
            begin, added = end + 1, added + 1
        if begin < steps.shape[0]:
            self._staged.setdefault(key, []).append(steps[begin:].clone())
        return added

    def _store(self, steps: TensorDictBase, pool: _EpisodePool, task_id: int, source) -> None:
        pixels = torch.cat([steps.get(keys.PIXELS), steps.get(("next", keys.PIXELS))[-1:]])
        actions = steps.get(keys.ACTION).reshape(steps.shape[0], -1).float()
        if pixels.dtype != torch.uint8:
            raise TypeError(f"pixels must be uint8 (got {pixels.dtype}): store the env's raw frames, not floats")
        limit = self.max_episode_steps[pool.name]
        if steps.shape[0] > limit:
            raise ValueError(
                f"an episode of {steps.shape[0]} steps is longer than max_episode_steps={limit} of the "
                f"{pool.name!r} pool; create the buffer with a larger max_episode_steps"
            )
        if self._image_shape is None:
            self._image_shape, self._action_dim = tuple(pixels.shape[1:]), actions.shape[-1]
        elif tuple(pixels.shape[1:]) != self._image_shape or actions.shape[-1] != self._action_dim:
            raise ValueError(
                f"episode with frames {tuple(pixels.shape[1:])} and {actions.shape[-1]}-D actions does not match the "
                f"buffer's frames {self._image_shape} and {self._action_dim}-D actions"
            )
        if steps.shape[0] < self.horizon and not self._warned_short:
            # kept (the buffer's contents stay those collected) but no slice of horizon steps fits in it
            logger.warning("an episode of %d steps is shorter than horizon=%d: it is stored but never sampled (warned once)",
                           steps.shape[0], self.horizon)
            self._warned_short = True
        source_id = -1 if source is None else _SOURCES.index(source)
        pool.add(self._next_uid, pixels, actions, task_id, source_id)
        self._next_uid += 1

    def _pool_for(self, source: Source | None) -> _EpisodePool:
        if source is not None and source not in _SOURCES:
            raise ValueError(f"source={source!r} must be 'random', 'video' or None")
        if self.random_fraction is None:
            return self.pools["all"]
        if source is None:
            raise ValueError("this buffer keeps a random and a video pool (random_fraction is set): pass source='random' or 'video'")
        return self.pools[source]

    def _task_id(self, task: str | None) -> int:
        if task is None:
            return -1
        if task not in self.tasks:
            self.tasks.append(task)
        return self.tasks.index(task)

    # -- reading -------------------------------------------------------------------------------
    def sample(self, batch_size: int | None = None) -> TensorDict:
        """A batch of relabelled slices.

        Returns:
            a TensorDict of batch ``[B]`` with ``"pixels"`` (x_t, uint8 ``[3, H, W]``),
            ``"goal_pixels"`` (x_{t+h}), ``"action_chunk"`` (``[h, A]``), ``"task_id"`` (index in
            :attr:`tasks`, -1 for none), ``"episode"`` (the stored episode's id) and
            ``"from_random_pool"`` (bool).
        """
        n = self.batch_size if batch_size is None else batch_size
        if self.random_fraction is None:
            counts = {"all": n}
        else:
            n_random = int(torch.binomial(torch.tensor(float(n)), torch.tensor(self.random_fraction), generator=self.generator))
            counts = {"random": n_random, "video": n - n_random}
            empty = [name for name in counts if self.pools[name].n_sampleable == 0]
            if len(empty) == 1:
                other = next(name for name in counts if name not in empty)
                counts = {other: n, empty[0]: 0}
        parts, from_random = [], []
        for name, count in counts.items():
            if count == 0:
                continue
            pool = self.pools[name]
            if pool.n_sampleable == 0:
                raise RuntimeError(
                    f"no episode to sample: episodes need at least horizon + 1 = {self.horizon + 1} frames; "
                    f"stats: {self.stats()}"
                )
            parts.append(pool.sample(count))
            from_random.append(torch.full((count,), name == "random"))
        batch = torch.cat(parts) if len(parts) > 1 else parts[0]
        batch.set(keys.FROM_RANDOM_POOL, torch.cat(from_random))
        return batch

    @property
    def n_sampleable(self) -> int:
        """Stored episodes long enough (``horizon + 1`` frames) to sample from, over all pools."""
        return sum(p.n_sampleable for p in self.pools.values())

    def __len__(self) -> int:
        """Stored episodes over all pools."""
        return sum(len(p.episodes) for p in self.pools.values())

    def stats(self) -> dict:
        """Episodes, frames and bytes per pool; episodes too short to sample; staged steps."""
        pools = {name: pool.stats() for name, pool in self.pools.items()}
        return {
            "pools": pools,
            "episodes": sum(p["episodes"] for p in pools.values()),
            "frames": sum(p["frames"] for p in pools.values()),
            "bytes": sum(p["bytes"] for p in pools.values()),
            "staged_steps": sum(sum(t.shape[0] for t in v) for v in self._staged.values()),
        }

    # -- checkpointing -------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything needed to resume (stored and staged steps, RNG, task names), as tensors and
        plain containers that ``torch.load(..., weights_only=True)`` reads back."""
        return {
            "pools": {name: pool.state_dict() for name, pool in self.pools.items()},
            "staged": [
                {"key": list(k), "steps": [t.to_dict() for t in v], "sizes": [t.shape[0] for t in v]}
                for k, v in self._staged.items()
            ],
            "tasks": list(self.tasks),
            "next_uid": self._next_uid,
            "generator": self.generator.get_state(),
            "shapes": {"image": list(self._image_shape or ()), "action_dim": self._action_dim or 0},
        }

    def load_state_dict(self, state: Mapping) -> None:
        """Restores a :meth:`state_dict` into a buffer built with the same arguments."""
        if set(state["pools"]) != set(self.pools):
            raise ValueError(f"state has pools {sorted(state['pools'])}, this buffer has {sorted(self.pools)}")
        for name, pool in self.pools.items():
            pool.load_state_dict(state["pools"][name])
        self._staged = {
            tuple(entry["key"]): [TensorDict(d, [size]) for d, size in zip(entry["steps"], entry["sizes"])]
            for entry in state["staged"]
        }
        self.tasks = list(state["tasks"])
        self._next_uid = int(state["next_uid"])
        self.generator.set_state(state["generator"])
        image = tuple(state["shapes"]["image"])
        self._image_shape = image or None
        self._action_dim = state["shapes"]["action_dim"] or None

    def dumps(self, path: str | Path) -> None:
        """Saves the buffer to a folder (``torch.save`` of :meth:`state_dict`)."""
        folder = Path(path)
        folder.mkdir(parents=True, exist_ok=True)
        torch.save(self.state_dict(), folder / "replay_buffer.pt")

    def loads(self, path: str | Path) -> None:
        """Loads a folder written by :meth:`dumps` (``weights_only=True``)."""
        file = Path(path) / "replay_buffer.pt"
        try:
            state = torch.load(file, map_location="cpu", weights_only=True)  # the storages live on the CPU
        except FileNotFoundError as err:
            raise FileNotFoundError(f"no replay buffer at {file}: a resume needs the run's checkpoint folder whole "
                                    "(an eval_only run scores without it)") from err
        except Exception as err:  # noqa: BLE001 - any unreadable file gets the same message
            raise ValueError(f"{file} is not a readable replay buffer checkpoint ({type(err).__name__}: {err})") from err
        self.load_state_dict(state)
