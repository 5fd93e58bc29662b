"""Worker processes that each own a stateful object (a collector of their own) and answer whole-episode requests.

Why not TorchRL's ``ParallelEnv`` here: it steps its envs in lockstep, one synchronisation per step, with the policy
in the parent, and its parent spin-polls for the workers' results. On the 2-core machine this project is measured on,
2 such workers collected random episodes at 1.09x one worker's frames/s, while 2 workers that each roll out a whole
episode and send it back once reached 1.93x (docs/results.md, ``bench/parallel_collection.py``). TorchRL's
multi-process collectors stream batches of one policy and cannot be asked for episode ``k`` of a given mode, which
Algorithm 1's schedule and the per-episode seeding need; so the pool is ours, on the standard library's
``ProcessPoolExecutor`` (spawned processes: no forked MuJoCo or CUDA state).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import shutil
import tempfile
import weakref
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

import torch

from torchrl_vg.collectors.env_workers import available_cores

logger = logging.getLogger(__name__)

_WORKER: Any = None  # the object this worker process built (one per process)


def _build(make_worker: Callable[[], Any], threads: int, built) -> None:
    global _WORKER
    torch.set_num_threads(threads)  # each worker its share of the cores (torch's default: all of them, in every worker)
    _WORKER = make_worker()
    built.wait()  # no worker answers before every worker is built (the start-up is paid once, at construction)


def _call(method: str, args: tuple) -> Any:
    return getattr(_WORKER, method)(*args)


class EpisodeInbox:
    """Stands in for the replay buffer of a worker's own collector: keeps the episodes it finishes (the learner stores
    them in its buffer).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> inbox = EpisodeInbox()
        >>> inbox.extend(TensorDict({"x": torch.zeros(4)}, [4]), source="random"), len(inbox.episodes)
        (4, 1)
    """

    random_fraction = 0.0  # a collector asks for a two-pool buffer; the learner's buffer is that

    def __init__(self) -> None:
        self.episodes: list = []

    def extend(self, tensordict, *, source: str | None = None, task: str | None = None) -> int:
        self.episodes.append(tensordict)
        return tensordict.numel()


def _pid() -> int:
    return os.getpid()


class EpisodeWorkers:
    """``num_workers`` processes, each with its own object built by ``make_worker()``, answering ``method(*args)``
    requests; :meth:`map` returns the answers in the order of the requests, whichever worker ran each.

    A worker that dies (killed, crashed) breaks the pool: a fresh pool is started, with a warning, and the requests
    not answered yet are asked again (at most ``max_restarts`` times per :meth:`map`), so a caller never sees half a
    batch. Requests must be deterministic in their arguments (an episode seeded by its index) for a retry to give the
    same answer.

    Args:
        make_worker: a picklable callable that builds a worker's object in its process, e.g.
            ``functools.partial(VideoGuidedCollector, make_envs, video_model, policy, inbox, ...)``.
        num_workers: worker processes.

    Keyword Args:
        method: the method of the object that :meth:`map` calls.
        max_restarts: pool restarts per :meth:`map` call before the error is raised.
        threads: torch threads per worker (default: the cores this process may use, shared by the workers).

    Examples:
        >>> import functools
        >>> workers = EpisodeWorkers(functools.partial(complex, 0, 1), 2, method="__mul__")  # each worker's object: 1j
        >>> workers.map([(2,), (1j,), (3,)])
        [2j, (-1+0j), 3j]
        >>> workers.shutdown()
    """

    def __init__(self, make_worker: Callable[[], Any], num_workers: int, *, method: str = "collect_episode", max_restarts: int = 3,
                 threads: int | None = None) -> None:
        if not (isinstance(num_workers, int) and num_workers >= 1):
            raise ValueError(f"num_workers={num_workers!r} must be a positive int")
        self.threads = threads or max(1, available_cores() // num_workers)
        self.make_worker, self.num_workers, self.method, self.max_restarts = make_worker, num_workers, method, max_restarts
        self.restarts = 0  #: pools started again after a worker died
        self._pool = self._start()

    def _start(self) -> ProcessPoolExecutor:
        """A pool with every worker started and built (the pool itself would start them at the first requests)."""
        context = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(self.num_workers, mp_context=context, initializer=_build,
                                   initargs=(self.make_worker, self.threads, context.Barrier(self.num_workers)))
        for future in [pool.submit(_pid) for _ in range(self.num_workers)]:  # each submit starts a process while none is idle
            future.result()
        return pool

    def map(self, requests: Sequence[tuple], *, on_answer: Callable[[int, Any], None] | None = None) -> list:
        """``[getattr(worker, method)(*args) for args in requests]``, run on the workers, in request order;
        ``on_answer(i, answer)`` is called as each answer is collected (in request order; e.g. a progress bar)."""
        answers: dict[int, Any] = {}
        for attempt in range(self.max_restarts + 1):
            pending = [i for i in range(len(requests)) if i not in answers]
            try:  # a pool found broken raises at submit (a worker died while idle) or at result (during a request)
                futures = {i: self._pool.submit(_call, self.method, tuple(requests[i])) for i in pending}
                for i, future in futures.items():
                    answers[i] = future.result()
                    if on_answer is not None:
                        on_answer(i, answers[i])
                return [answers[i] for i in range(len(requests))]
            except BrokenProcessPool as err:
                if attempt == self.max_restarts:
                    raise RuntimeError(f"episode workers died {attempt + 1} times in one call; the last: {err}") from err
                left = len(requests) - len(answers)
                logger.warning("an episode worker died (%s); starting the workers again and asking %d requests again", err, left)
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = self._start()
                self.restarts += 1
        raise AssertionError("unreachable")

    def pids(self) -> list[int]:
        """The worker processes' ids."""
        return sorted(self._pool._processes)  # the executor's own table of its processes (no public accessor)

    def shutdown(self) -> None:
        """Stops the worker processes (their objects are released as each process exits)."""
        self._pool.shutdown(wait=True, cancel_futures=True)


class WeightsFile:
    """The weights a learner hands its worker processes between requests: :meth:`write` saves the state dicts of some
    modules to one file (in a folder of its own, removed with this object) and returns a new version; a worker given
    ``(path, version)`` with a request calls :func:`read_weights` to load them into its own copies once per version.
    One file read once by each worker, instead of the weights pickled into every request.

    Examples:
        >>> import torch
        >>> learner, copy = torch.nn.Linear(2, 2), torch.nn.Linear(2, 2)
        >>> weights = WeightsFile()
        >>> version = weights.write(policy=learner, video_model=None)  # None: a module-less video model (the oracle)
        >>> read_weights(weights.path, version, 0, policy=copy, video_model=None)
        1
        >>> torch.equal(copy.weight, learner.weight)
        True
        >>> weights.close()
    """

    def __init__(self) -> None:
        folder = Path(tempfile.mkdtemp(prefix="torchrl_vg_weights_"))
        self._finalizer = weakref.finalize(self, shutil.rmtree, folder, ignore_errors=True)
        self.path = folder / "weights.pt"
        self.version = 0  #: how many times :meth:`write` wrote the file

    def write(self, **modules) -> int:
        """Writes ``name=module`` state dicts (on the CPU; ``None`` or a non-module is written as ``None``); returns the
        new version."""
        state = {name: {k: v.detach().cpu() for k, v in m.state_dict().items()} if isinstance(m, torch.nn.Module) else None
                 for name, m in modules.items()}
        partial = self.path.with_suffix(".tmp")
        torch.save(state, partial)
        os.replace(partial, self.path)  # whole or not at all
        self.version += 1
        return self.version

    def close(self) -> None:
        """Removes the file and its folder."""
        self._finalizer()


def read_weights(path: str | Path, version: int, loaded: int, **modules) -> int:
    """Loads a :class:`WeightsFile`'s state dicts into ``name=module`` (a name written as ``None`` is skipped) when
    ``version`` is newer than ``loaded``; returns the version the modules now hold."""
    if version <= loaded:
        return loaded
    state = torch.load(path, map_location="cpu", weights_only=True)
    for name, module in modules.items():
        if state.get(name) is not None:
            module.load_state_dict(state[name])
    return version
