"""Collection past one machine: Algorithm 1's episodes run by Ray actors, stored by the learner.

The learner keeps the schedule (n_r, n_r', q_r, q_v, as :class:`VideoGuidedCollector`) and the replay buffer;
each :class:`CollectionWorker` is a Ray actor that owns every task's envs, random policy, video model and a copy
of the acting policy (an in-process :class:`VideoGuidedCollector` of its own), and returns whole episodes::

    learner                                         workers (Ray actors, any machine of the cluster)
    step(i): requests (task, mode, episode k) ----> seed the layout with episode_seed(seed, task, mode, k),
             EMA state_dict pushed first            roll out one episode (uint8 pixels)
    buffer.extend(episode, source=mode) <---------- the whole episode as a TensorDict

Episode k of a (task, mode) is the in-process collector's episode k (:meth:`VideoGuidedCollector.collect_episode`:
its layout, random draws, subgoal budgets and policy noise are seeded by the episode's coordinates alone), whichever
worker runs it, so a run gives the same episodes whatever its worker count.

Faults: a worker that dies (its process killed, its machine gone) is replaced by a fresh actor, which gets the
latest weights, and its episode is requested again, with a warning; an episode reaches the buffer only whole,
and in the order of the requests, so the buffer and the schedule do not depend on which worker finished first.
"""

from __future__ import annotations

import logging
import os
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from tqdm.auto import tqdm

from torchrl_vg.collectors.episode_workers import EpisodeInbox
from torchrl_vg.collectors.video_guided_collector import _MODES, ModeStats, VideoGuidedCollector
from torchrl_vg.data.hindsight_replay_buffer import HindsightReplayBuffer
from torchrl_vg.video_model import VideoModel

logger = logging.getLogger(__name__)

_INSTALL = 'Ray collection needs ray: pip install "torchrl_vg[ray]"'


def _import_ray():
    try:
        import ray
    except ImportError as err:  # the optional extra
        raise ImportError(_INSTALL) from err
    return ray


class CollectionWorker:
    """One collection worker: a :class:`VideoGuidedCollector` of its own whose episodes go back to the caller.

    Run as a Ray actor by :class:`RayVideoGuidedCollector` (``ray.remote(CollectionWorker)``); as a plain object it
    collects in this process, which is how it is shown here.

    Args:
        make_envs, video_model, policy: as :class:`VideoGuidedCollector` (pickled to the worker: the env factories
            must be picklable, e.g. ``functools.partial(make_metaworld_env, ...)``).

    Keyword Args:
        **collector_kwargs: the other arguments of :class:`VideoGuidedCollector` (schedule, episode lengths,
            ``make_video_envs``, ``random_policy_kwargs``, ``steps_per_subgoal``, ``seed``).

    Examples:
        >>> import functools
        >>> from torchrl_vg.envs import make_metaworld_env
        >>> from torchrl_vg.modules import ChunkedDiffusionActor
        >>> from torchrl_vg.video import OracleVideoModel
        >>> make = functools.partial(make_metaworld_env, "door-open-v3", image_size=16, max_episode_steps=10, sim_state=True, state="full")
        >>> actor = ChunkedDiffusionActor(make().action_spec, image_size=16, horizon=4, n_action_steps=2, preset="small")
        >>> worker = CollectionWorker({"open the door": make}, OracleVideoModel(image_size=16), actor.as_multistep(),
        ...     episode_steps=10, steps_per_subgoal=3)
        >>> episode = worker.episode("open the door", "random", 0)
        >>> episode.batch_size, episode["pixels"].dtype
        (torch.Size([10]), torch.uint8)
        >>> worker.set_weights(actor.as_multistep().state_dict(), version=1)
        1
        >>> worker.shutdown()
    """

    def __init__(
        self,
        make_envs: Mapping[str, Callable[[], EnvBase]],
        video_model: VideoModel,
        policy: TensorDictModuleBase,
        **collector_kwargs: Any,
    ) -> None:
        self.policy = policy
        self.weights_version = 0
        self._inbox = EpisodeInbox()
        self.collector = VideoGuidedCollector(make_envs, video_model, policy, self._inbox, **collector_kwargs)

    def ready(self) -> int:
        """The worker's process id, once it is built."""
        return os.getpid()

    def set_weights(self, state: Mapping[str, torch.Tensor], version: int) -> int:
        """Loads the learner's (EMA) weights into the acting policy; returns ``version``."""
        self.policy.load_state_dict(state)
        self.weights_version = version
        return version

    def policy_state(self) -> tuple[int, dict[str, torch.Tensor]]:
        """The version and the weights the acting policy has now."""
        return self.weights_version, {k: v.detach().clone() for k, v in self.policy.state_dict().items()}

    def episode(self, task: str, mode: str, index: int) -> TensorDictBase:
        """Episode ``index`` of ``task`` in ``mode`` (:meth:`VideoGuidedCollector.collect_episode`): seeded by its
        coordinates, so any worker gives the same episode."""
        return self.collector.collect_episode(task, mode, index)

    def shutdown(self) -> None:
        self.collector.shutdown()


class RayVideoGuidedCollector:
    """:class:`VideoGuidedCollector`'s schedule and interface, its episodes collected by Ray actors.

    TorchRL's ``RayCollector`` is not used: it streams batches of one policy from every remote collector, while
    Algorithm 1 asks for episodes of a given mode (random or EMA policy) and task on demand, each seeded by its
    index, with the EMA weights pushed only before video-guided ones; so the workers are Ray actors of our own.

    Args:
        make_envs, video_model, policy, buffer: as :class:`VideoGuidedCollector`; ``policy`` is the learner's acting
            policy (on ``ema.module``): its ``state_dict()`` is pushed to the workers before video-guided episodes.

    Keyword Args:
        num_workers: Ray actors collecting episodes.
        address: the Ray cluster to join (``"auto"``, ``"ray://host:10001"``); ``None``: a local Ray instance.
            Ignored when Ray is already initialized.
        ray_init_kwargs: more arguments of ``ray.init`` (e.g. ``num_cpus``).
        worker_cpus: CPUs each actor reserves.
        max_restarts: worker replacements per collection call before the error is raised.
        **collector_kwargs: the other arguments of :class:`VideoGuidedCollector` (the schedule, episode lengths,
            ``make_video_envs``, ``random_policy_kwargs``, ``steps_per_subgoal``, ``seed``).

    Examples:
        >>> # needs ray (pip install "torchrl_vg[ray]"); tests/collectors/test_ray_collection.py runs it
        >>> collector = RayVideoGuidedCollector({"open the door": make}, OracleVideoModel(image_size=16), policy, buffer,
        ...     num_workers=2, ray_init_kwargs={"num_cpus": 2}, episode_steps=10, n_random_init=4)  # doctest: +SKIP
        >>> collector.bootstrap(progress=False); collector.step(200)  # doctest: +SKIP
        {'random': 0, 'video': 1}
        >>> collector.shutdown()  # doctest: +SKIP
    """

    def __init__(
        self,
        make_envs: Mapping[str, Callable[[], EnvBase]],
        video_model: VideoModel,
        policy: TensorDictModuleBase,
        buffer: HindsightReplayBuffer,
        *,
        num_workers: int = 2,
        address: str | None = None,
        ray_init_kwargs: Mapping | None = None,
        worker_cpus: float = 1,
        max_restarts: int = 3,
        **collector_kwargs: Any,
    ) -> None:
        if buffer.random_fraction is None:
            raise ValueError("the buffer must keep random and video pools: HindsightReplayBuffer(..., random_fraction=0.3)")
        if not (isinstance(num_workers, int) and num_workers >= 1):
            raise ValueError(f"num_workers={num_workers!r} must be a positive int")
        defaults = {"n_random_init": 200, "n_random_extra": 10, "random_every": 500, "video_every": 200, "seed": 0}
        for name, default in defaults.items():
            value = collector_kwargs.get(name, default)
            if not (isinstance(value, int) and value >= 0):
                raise ValueError(f"{name}={value!r} must be an int >= 0")
            setattr(self, name, value)
        self._ray = ray = _import_ray()
        self._own_ray = not ray.is_initialized()
        if self._own_ray:
            init = {"include_dashboard": False, "log_to_driver": False, **dict(ray_init_kwargs or {})}
            ray.init(address=address, **init)
            logger.info("Ray: %s", "local instance" if address is None else f"joined {address}")
        env_vars = {k: os.environ[k] for k in ("MUJOCO_GL", "PYOPENGL_PLATFORM") if k in os.environ}
        self._actor_class = ray.remote(num_cpus=worker_cpus, runtime_env={"env_vars": env_vars} if env_vars else None)(CollectionWorker)
        # put once: a replacement worker is built from the same objects (the video model can be large)
        self._init_args = (ray.put(dict(make_envs)), ray.put(video_model), ray.put(policy), dict(collector_kwargs))
        self.buffer, self.policy, self.max_restarts = buffer, policy, max_restarts
        self.tasks = list(make_envs)
        self.stats = {task: {"random": ModeStats(), "video": ModeStats()} for task in self.tasks}
        self.success_steps = {task: deque(maxlen=1024) for task in self.tasks}  # as VideoGuidedCollector's (its store)
        self.iteration = 0
        self.restarts = 0  #: workers replaced so far
        self._weights_version, self._weights = 0, None
        #: set by :meth:`shutdown`: the workers are stopped, nothing collects after it (:meth:`summary` and :meth:`state_dict` stay)
        self.closed = False
        self.workers = [self._start_worker() for _ in range(num_workers)]
        try:
            pids = ray.get([w.ready.remote() for w in self.workers])
        except Exception:
            self.shutdown()
            raise
        logger.info("%d Ray collection workers ready (pids %s)", num_workers, pids)

    def _start_worker(self):
        make_envs, video_model, policy, kwargs = self._init_args
        worker = self._actor_class.remote(make_envs, video_model, policy, **kwargs)
        if self._weights is not None:
            worker.set_weights.remote(self._weights, self._weights_version)
        return worker

    def _check_open(self) -> None:
        if self.closed:  # no worker is left (and ray.put would start a new local Ray instance)
            raise RuntimeError("this Ray collector is shut down (its workers are stopped: a trainer stops them before its final evaluation); "
                               "build a new one, or resume the run (resume=true) with a larger budget to collect more")

    def push_weights(self) -> None:
        """Sends the acting policy's weights (the EMA average) to every worker; their next episodes act with them."""
        self._check_open()
        self._weights_version += 1
        state = {k: v.detach().cpu() for k, v in self.policy.state_dict().items()}
        self._weights = self._ray.put(state)
        for worker in self.workers:
            worker.set_weights.remote(self._weights, self._weights_version)

    def _run(self, requests: list[tuple[str, str]], progress: bool = False) -> None:
        """Collects one episode per ``(task, mode)`` request over the workers; stores them in request order."""
        self._check_open()
        ray = self._ray
        jobs = deque()
        for task, mode in requests:
            index = self.stats[task][mode].episodes + sum(1 for t, m, _ in jobs if (t, m) == (task, mode))
            jobs.append((task, mode, index))
        order = list(jobs)
        done: dict[int, TensorDictBase] = {}
        running: dict[Any, tuple[int, tuple[str, str, int]]] = {}  # ref -> (worker slot, job)
        idle = deque(range(len(self.workers)))
        restarts, stored = 0, 0
        bar = tqdm(total=len(order), desc="episodes on Ray workers", disable=not progress, leave=False)
        while stored < len(order):
            while idle and jobs:
                slot, job = idle.popleft(), jobs.popleft()
                running[self.workers[slot].episode.remote(*job)] = (slot, job)
            (ref,), _ = ray.wait(list(running), num_returns=1)
            slot, job = running.pop(ref)
            try:
                done[order.index(job)] = ray.get(ref)
            except ray.exceptions.RayActorError as err:
                restarts += 1
                if restarts > self.max_restarts:
                    raise RuntimeError(f"Ray collection workers died {restarts} times in one collection; the last: {err}") from err
                logger.warning("Ray collection worker %d died during %s episode %d of %r; replacing it and requesting the episode again",
                               slot, job[1], job[2], job[0])
                self.workers[slot] = self._start_worker()
                self.restarts += 1
                jobs.appendleft(job)
            idle.append(slot)
            while stored in done:  # the finished prefix, in request order
                self.store(*order[stored][:2], done.pop(stored))
                stored += 1
                bar.update()
        bar.close()

    store = VideoGuidedCollector.store

    def bootstrap(self, progress: bool = True) -> None:
        """The initial random episodes (``n_random_init`` per task), spread over the workers."""
        logger.info("collecting %d random episodes per task on %d Ray workers", self.n_random_init, len(self.workers))
        self._run([(task, "random") for task in self.tasks for _ in range(self.n_random_init)], progress=progress)

    def collect(self, mode: str, n_episodes: int = 1) -> None:
        """Collects ``n_episodes`` episodes of ``mode`` (``"random"`` or ``"video"``) per task, off schedule."""
        if mode not in _MODES:
            raise ValueError(f"mode={mode!r} must be 'random' or 'video'")
        if mode == "video":
            self.push_weights()
        self._run([(task, mode) for task in self.tasks for _ in range(n_episodes)])

    def step(self, iteration: int) -> dict[str, int]:
        """Collects what the schedule asks for at train ``iteration`` (as :meth:`VideoGuidedCollector.step`)."""
        self.iteration = iteration
        requests = []
        if self.video_every and iteration % self.video_every == 0:
            self.push_weights()
            requests += [(task, "video") for task in self.tasks]
        if self.n_random_extra and self.random_every and iteration % self.random_every == 0:
            requests += [(task, "random") for task in self.tasks for _ in range(self.n_random_extra)]
        self._run(requests)
        return {mode: sum(m == mode for _, m in requests) for mode in _MODES}

    summary = VideoGuidedCollector.summary

    def state_dict(self) -> dict:
        """The schedule's position and counts (the workers reseed every episode, so they keep no state)."""
        return {
            "iteration": self.iteration,
            "stats": {t: {m: [s.episodes, s.frames, s.successes, [list(h) for h in s.history]] for m, s in modes.items()} for t, modes in self.stats.items()},
        }

    def load_state_dict(self, state: Mapping) -> None:
        self.iteration = int(state["iteration"])
        for task, modes in state["stats"].items():
            for mode, (episodes, frames, successes, history) in modes.items():
                self.stats[task][mode] = ModeStats(episodes, frames, successes, [(int(i), bool(s)) for i, s in history])

    def shutdown(self) -> None:
        """Stops the workers (and the local Ray instance this collector started); collecting after it raises."""
        ray = self._ray
        self.closed = True
        for worker in getattr(self, "workers", []):
            try:
                ray.get(worker.shutdown.remote(), timeout=30)
            except Exception:  # a dead worker has nothing to close
                pass
            ray.kill(worker)
        self.workers = []
        if self._own_ray and ray.is_initialized():
            ray.shutdown()
