"""The hindsight-relabelling episode replay buffer of the paper.

Everything the robot saw is stored as whole episodes, and training relabels in hindsight: a slice
``(x_t, a_t .. a_{t+h-1}, x_{t+h})`` teaches "to get from x_t to x_{t+h}, do these actions", whatever
goal was used when the episode was collected.

Layout of one pool (the paper's release keeps two, random and video-guided)::

    frames storage (uint8, memory or memmap)   x_0  x_1  ...  x_T   | next episode ...
    index storage  (small, in memory)          e,a0 e,a1 ... e,pad  | (e = episode id)
                                               |---- slice of h + 1 frames ----|
                                               x_t = start, x_{t+h} = goal, a_t..a_{t+h-1}

An episode of T steps is stored as its T + 1 observations; the action stored with frame t is a_t
(the last frame carries a zero pad that is never read). Built from TorchRL's replay parts: each pool
is a ``ReplayBuffer`` over the index storage, whose ``SliceSampler`` draws slices of ``h + 1``
consecutive frames of one episode (``strict_length``: shorter episodes are never drawn) and whose
:class:`EpisodeWriter` writes whole episodes; the pools are the members of a ``ReplayBufferEnsemble``:
one generator seeds every part (``set_rng``), its ``dumps``/``loads`` checkpoint them. Which pool
serves each slice is a binomial draw of ours (``HindsightReplayBuffer._draw_slices`` says why).

Why two storages: ``SliceSampler.sample`` reads every key of its storage at the sampled indices,
which on the pixel storage would copy ``h + 1`` images per slice (~100 ms a batch at 128x128)
instead of the 2 a sample needs; the writer keeps the pixels in a second storage at the same slots.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, ReplayBuffer, ReplayBufferEnsemble, SliceSampler, Storage

from torchrl_vg import keys
from torchrl_vg.data.episode_writer import EpisodeWriter

logger = logging.getLogger(__name__)

Source = Literal["random", "video"]
_SOURCES = ("random", "video")
_CHECKPOINT_FILE = "replay_buffer.pt"
_FORMAT = 2  # 1: one torch.save file (before the buffer was assembled from TorchRL parts)


def _bytes_per_slot(storage: Storage) -> int:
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
        seed: seeds the pool choice and the slice draws (one generator, set on every TorchRL part
            with ``set_rng``).

    Attributes:
        pools: pool name (``"all"``, or ``"random"`` and ``"video"``) -> its :class:`EpisodeWriter`,
            which holds the pool's ``episodes``, its ``frames`` and ``index`` storages.
        replay: the TorchRL ``ReplayBufferEnsemble`` whose members are the pools.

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
        generator = torch.Generator()
        if seed is None:
            generator.seed()
        else:
            generator.manual_seed(seed)
        root = Path(path) if path is not None else None
        members = []
        for name in names:
            n = (capacities[name] + 1) * (lengths[name] + 1)  # EpisodeWriter.capacity_frames
            frames = LazyMemmapStorage(n, scratch_dir=root / name if root else None) if storage == "memmap" else LazyTensorStorage(n)
            writer = EpisodeWriter(capacities[name], lengths[name] + 1, frames=frames, min_frames=horizon + 1)
            sampler = SliceSampler(slice_len=horizon + 1, traj_key=keys.EPISODE, strict_length=True, cache_values=True, truncated_key=None)
            members.append(ReplayBuffer(storage=LazyTensorStorage(n), sampler=sampler, writer=writer))
        self.replay = ReplayBufferEnsemble(*members, generator=generator)  # sets the generator on every part (set_rng)
        self.pools: dict[str, EpisodeWriter] = {name: member.writer for name, member in zip(names, members)}
        self._members = dict(zip(names, members))
        self.tasks: list[str] = []
        self._staged: dict[tuple, list[TensorDictBase]] = {}
        self._next_uid = 0
        self._warned_short = False
        self._image_shape: tuple[int, ...] | None = None
        self._action_dim: int | None = None

    @property
    def generator(self) -> torch.Generator:
        """The generator of the pool choice and the slice draws (a new object after :meth:`loads`)."""
        return self.replay._rng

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
                added += self._add_steps((pool, task_id, *stream), steps, pool, task_id)
        return added

    def _add_steps(self, key: tuple, steps: TensorDictBase, pool: str, task_id: int) -> int:
        done = steps.get(("next", keys.DONE)).reshape(-1)
        ends = done.nonzero().reshape(-1).tolist()
        begin, added = 0, 0
        for end in ends:
            pieces = self._staged.pop(key, []) + [steps[begin : end + 1]]
            self._store(torch.cat(pieces) if len(pieces) > 1 else pieces[0], pool, task_id)
            begin, added = end + 1, added + 1
        if begin < steps.shape[0]:
            self._staged.setdefault(key, []).append(steps[begin:].clone())
        return added

    def _store(self, steps: TensorDictBase, pool: str, task_id: int) -> None:
        pixels = torch.cat([steps.get(keys.PIXELS), steps.get(("next", keys.PIXELS))[-1:]])
        actions = steps.get(keys.ACTION).reshape(steps.shape[0], -1).float()
        if pixels.dtype != torch.uint8:
            raise TypeError(f"pixels must be uint8 (got {pixels.dtype}): store the env's raw frames, not floats")
        limit = self.max_episode_steps[pool]
        if steps.shape[0] > limit:
            raise ValueError(
                f"an episode of {steps.shape[0]} steps is longer than max_episode_steps={limit} of the "
                f"{pool!r} pool; create the buffer with a larger max_episode_steps"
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
        n = pixels.shape[0]
        episode = TensorDict(
            {
                keys.PIXELS: pixels,
                keys.ACTION: torch.cat([actions, actions.new_zeros(1, actions.shape[-1])]),
                keys.EPISODE: torch.full((n,), self._next_uid, dtype=torch.int64),
                keys.TASK_ID: torch.full((n,), task_id, dtype=torch.int64),
            },
            [n],
        )
        self._members[pool].extend(episode)
        self._next_uid += 1

    def _pool_for(self, source: Source | None) -> str:
        if source is not None and source not in _SOURCES:
            raise ValueError(f"source={source!r} must be 'random', 'video' or None")
        if self.random_fraction is None:
            return "all"
        if source is None:
            raise ValueError("this buffer keeps a random and a video pool (random_fraction is set): pass source='random' or 'video'")
        return source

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
        sampleable = {name: writer.n_sampleable > 0 for name, writer in self.pools.items()}
        if not any(sampleable.values()):
            raise RuntimeError(
                f"no episode to sample: episodes need at least horizon + 1 = {self.horizon + 1} frames; stats: {self.stats()}"
            )
        parts = [self._relabel(name, slots) for name, slots in self._draw_slices(n, sampleable).items()]
        return torch.cat(parts) if len(parts) > 1 else parts[0]

    def _draw_slices(self, n: int, sampleable: dict[str, bool]) -> dict[str, torch.Tensor]:
        """The slots ``[k, h + 1]`` of the slices each pool serves, drawn by the pool's SliceSampler."""
        counts = {"all": n}
        if len(self.pools) == 2:
            # Not TorchRL's SamplerEnsemble.sample: a pool per slice needs num_buffer_sampled = batch
            # size, and its per-slice bookkeeping took 1.9 ms a batch of 64 against 0.9 ms for the
            # two SliceSampler calls (two pools at 128x128: 18.96 vs 17.35 ms a sample, 1.09x; at 16x16
            # 2.95 vs 1.90 ms). This binomial draw also gives a seed the batches it gave before.
            n_random = int(torch.binomial(torch.tensor(float(n)), torch.tensor(self.random_fraction), generator=self.generator))
            counts = {"random": n_random, "video": n - n_random}
            if not all(sampleable.values()):  # the other pool serves the whole batch
                counts = {name: n if sampleable[name] else 0 for name in counts}
        slices = {}
        for name, count in counts.items():
            if count:
                member = self._members[name]
                flat, _ = member.sampler.sample(member.storage, count * (self.horizon + 1))
                slices[name] = flat[0].view(count, self.horizon + 1)
        return slices

    def _relabel(self, pool: str, slots: torch.Tensor) -> TensorDict:
        """Start frame, goal frame h steps later, the h actions between: only 2 frames read per slice.

        Not ``ReplayBufferEnsemble.sample``: it reads each slice's index rows from its member storage
        one by one, 11.2 ms a batch of 64 (two pools, the index storages alone) against 1.6 ms for its
        SamplerEnsemble's draw.
        """
        writer = self.pools[pool]
        index = writer.index[:]
        pixels = writer.frames[:].get(keys.PIXELS)
        start, goal = slots[:, 0], slots[:, self.horizon]
        return TensorDict(
            {
                keys.PIXELS: pixels[start],
                keys.GOAL_PIXELS: pixels[goal],
                keys.ACTION_CHUNK: index.get(keys.ACTION)[slots[:, : self.horizon]],
                keys.TASK_ID: index.get(keys.TASK_ID)[start],
                keys.EPISODE: index.get(keys.EPISODE)[start],
                keys.FROM_RANDOM_POOL: torch.full((slots.shape[0],), pool == "random"),
            },
            [slots.shape[0]],
        )

    @property
    def n_sampleable(self) -> int:
        """Stored episodes long enough (``horizon + 1`` frames) to sample from, over all pools."""
        return sum(writer.n_sampleable for writer in self.pools.values())

    def __len__(self) -> int:
        """Stored episodes over all pools."""
        return sum(len(writer.episodes) for writer in self.pools.values())

    def stats(self) -> dict:
        """Episodes, frames and bytes per pool; episodes too short to sample; staged steps."""
        pools = {}
        for name, writer in self.pools.items():
            lengths = [e[2] for e in writer.episodes]
            # TorchRL's lazy storages allocate every slot at the first write (memmap: on disk).
            per_frame = _bytes_per_slot(writer.frames) + _bytes_per_slot(writer.index)
            pools[name] = {
                "episodes": len(lengths),
                "frames": sum(lengths),
                "sampleable_episodes": writer.n_sampleable,
                "too_short_episodes": len(lengths) - writer.n_sampleable,
                "evicted_episodes": writer.n_evicted,
                "bytes_per_frame": per_frame,
                "bytes": per_frame * writer.capacity_frames,
                "capacity_frames": writer.capacity_frames,
            }
        return {
            "pools": pools,
            "episodes": sum(p["episodes"] for p in pools.values()),
            "frames": sum(p["frames"] for p in pools.values()),
            "bytes": sum(p["bytes"] for p in pools.values()),
            "staged_steps": sum(sum(t.shape[0] for t in v) for v in self._staged.values()),
        }

    # -- checkpointing -------------------------------------------------------------------------
    def _own_state(self) -> dict:
        """What the TorchRL parts do not hold: the staged steps, task names and shapes."""
        return {
            "format": _FORMAT,
            "pools": {name: [w.capacity_episodes, w.max_episode_frames] for name, w in self.pools.items()},
            "staged": [
                {"key": list(k), "steps": [t.to_dict() for t in v], "sizes": [t.shape[0] for t in v]}
                for k, v in self._staged.items()
            ],
            "tasks": list(self.tasks),
            "next_uid": self._next_uid,
            "shapes": {"image": list(self._image_shape or ()), "action_dim": self._action_dim or 0},
        }

    def _check_state(self, state: Any, where: str) -> None:
        if not (isinstance(state, Mapping) and "format" in state):
            if isinstance(state, Mapping) and "pools" in state and "generator" in state:
                raise ValueError(f"{where} is a replay buffer of an older torchrl_vg (one file, before the buffer was built from "
                                 "TorchRL parts), which this version cannot load: start the run afresh (without resume), or "
                                 "resume it with the torchrl_vg that wrote it")
            raise ValueError(f"{where} is not a replay buffer checkpoint (no 'format' entry): pass a folder written by dumps()")
        if state["format"] != _FORMAT:
            raise ValueError(f"{where} has replay buffer format {state['format']!r}; this torchrl_vg reads format {_FORMAT}")
        theirs = {name: list(v) for name, v in state["pools"].items()}
        mine = {name: [w.capacity_episodes, w.max_episode_frames] for name, w in self.pools.items()}
        if set(theirs) != set(mine):
            raise ValueError(f"{where} has pools {sorted(theirs)}, this buffer has {sorted(mine)}: build the buffer with "
                             "the random_fraction of the run that wrote it (None: one pool)")
        if theirs != mine:
            raise ValueError(f"{where} holds pools of [capacity_episodes, max_episode_steps + 1] {theirs}, this buffer {mine}: "
                             "build the buffer with the capacity_episodes and max_episode_steps of the run that wrote it")

    def _load_own_state(self, state: Mapping) -> None:
        self._staged = {
            tuple(entry["key"]): [TensorDict(d, [size]) for d, size in zip(entry["steps"], entry["sizes"])]
            for entry in state["staged"]
        }
        self.tasks = list(state["tasks"])
        self._next_uid = int(state["next_uid"])
        self._image_shape = tuple(state["shapes"]["image"]) or None
        self._action_dim = state["shapes"]["action_dim"] or None

    def state_dict(self) -> dict:
        """Everything needed to resume (stored and staged steps, RNG, task names), as tensors and
        plain containers that ``torch.load(..., weights_only=True)`` reads back."""
        return {**self._own_state(), "replay": self.replay.state_dict()}

    def load_state_dict(self, state: Mapping) -> None:
        """Restores a :meth:`state_dict` into a buffer built with the same arguments."""
        self._check_state(state, "state")
        self.replay.load_state_dict(state["replay"])
        self._load_own_state(state)

    def dumps(self, path: str | Path) -> None:
        """Saves the buffer to a folder: the pools with TorchRL's ``ReplayBufferEnsemble.dumps``
        (memory-mapped files under ``pools/``), the rest in ``replay_buffer.pt``."""
        folder = Path(path)
        folder.mkdir(parents=True, exist_ok=True)
        self.replay.dumps(folder / "pools")
        torch.save(self._own_state(), folder / _CHECKPOINT_FILE)

    def loads(self, path: str | Path) -> None:
        """Loads a folder written by :meth:`dumps` (``weights_only=True``) into a buffer built with
        the same capacities and episode lengths."""
        folder = Path(path)
        file = folder / _CHECKPOINT_FILE
        try:
            state = torch.load(file, map_location="cpu", weights_only=True)  # the storages live on the CPU
        except FileNotFoundError as err:
            raise FileNotFoundError(f"no replay buffer at {file}: a resume needs the run's checkpoint folder whole "
                                    "(an eval_only run scores without it)") from err
        except Exception as err:  # noqa: BLE001 - any unreadable file gets the same message
            raise ValueError(f"{file} is not a readable replay buffer checkpoint ({type(err).__name__}: {err})") from err
        self._check_state(state, str(file))
        try:
            self.replay.loads(folder / "pools")
        except Exception as err:  # noqa: BLE001 - a missing or damaged file of TorchRL's layout, named
            raise ValueError(f"{folder / 'pools'} is not a readable replay buffer checkpoint ({type(err).__name__}: {err}); "
                             "a resume needs the run's checkpoint folder whole") from err
        self._load_own_state(state)
