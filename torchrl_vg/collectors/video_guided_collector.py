"""Collection on the paper's schedule: random-chunk exploration and video-guided rollouts.

Each task gets two envs of its own: one runs the random policy (``random_policy``:
:class:`ChunkedRandomPolicy` by default, :class:`DiscreteChunkedRandomPolicy` for discrete actions, or
any factory ``(action_spec, *, seed, **random_policy_kwargs) -> policy``), the other the
goal-conditioned actor (EMA weights) with :class:`VideoSubgoalTransform` goals from the video model.
Each episode is one TorchRL ``EnvBase.rollout`` from its own seeded reset that stops at its first
``done`` (the step limit, or an early end: a success that terminates, object navigation's ``done``
action), and goes whole into the :class:`HindsightReplayBuffer` tagged by source. (A TorchRL
``Collector`` yields a fixed number of frames: it resets after the episode's last step and, after an
early end, steps the policy and env through a throw-away episode until its batch is full; nothing of
that was kept. Measured on object navigation, whose episodes end early and whose resets cost several
steps: ``bench/other_envs_throughput.py``.)

Schedule (Algorithm 1, with the paper's names): ``n_random_init`` random episodes per task before
training (n_r), ``n_random_extra`` more every ``random_every`` iterations (n_r', q_r), and one
video-guided episode per task every ``video_every`` iterations (q_v).

Reproducibility: an episode is a function of ``(seed, task, mode, episode index)`` alone
(:func:`episode_seed`): its reset's layout (envs built on :class:`~torchrl_vg.envs.PixelTaskWrapper`, i.e.
``make_metaworld_env`` / ``make_gym_env`` / ``make_objectnav_env``), the random policy's draws (its
``seed_envs``, which both random policies here have), the subgoal budgets and plan sampling
(``VideoSubgoalTransform.seed_envs``) and the acting policy's sampling noise (the torch RNG, forked for the
episode so that the learner's own stream does not move). So a run resumed from a checkpoint collects the same
episodes as one that was never interrupted, and random episodes are the same whatever ``num_workers``
(and on Ray workers, :mod:`torchrl_vg.collectors.ray_collection`).

Random episodes can run on ``num_workers`` worker processes (:class:`~torchrl_vg.collectors.episode_workers.EpisodeWorkers`),
each a collector of its own that rolls out whole episodes and sends each back once (why not a lockstep ``ParallelEnv``:
that module's docstring). So can the video-guided episodes of a multi-task run (one per task every q_v, all at once,
with the policy's and video model's weights of that moment written once for the workers:
:class:`~torchrl_vg.collectors.episode_workers.WeightsFile`); one task's single episode runs in this process.
"""

from __future__ import annotations

import collections
import functools
import gc
import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import Compose, EnvBase, ExplorationType, InitTracker, TransformedEnv, set_exploration_type
from tqdm.auto import tqdm

from torchrl_vg import keys
from torchrl_vg.collectors.env_workers import resolve_num_workers
from torchrl_vg.collectors.episode_workers import EpisodeInbox, EpisodeWorkers, WeightsFile, read_weights
from torchrl_vg.data.hindsight_replay_buffer import HindsightReplayBuffer
from torchrl_vg.envs.pixel_env import PixelTaskWrapper, find_pixel_wrapper
from torchrl_vg.envs.transforms.video_subgoal import VideoSubgoalTransform
from torchrl_vg.exploration.chunked_random_policy import ChunkedRandomPolicy
from torchrl_vg.video_model import VideoModel, video_module

logger = logging.getLogger(__name__)

_MODES = ("random", "video")
_SEED_MODES = (*_MODES, "eval")  # evaluation's episodes are seeded by the same function (mode "eval")

#: builds one task's random policy: ``factory(action_spec, seed=..., **random_policy_kwargs)``
#: (:class:`ChunkedRandomPolicy` and :class:`DiscreteChunkedRandomPolicy` are such factories)
RandomPolicyFactory = Callable[..., TensorDictModuleBase]


def ended_episode(rollout, mode: str = "random", task: str = "", limit: int | None = None):
    """``rollout`` (``[T]``, stopped at its first ``done``) when its last step ends the episode; a clear error when it
    does not (an env whose step limit is longer than the episode's ``limit``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> ended_episode(TensorDict({("next", "done"): torch.tensor([[False], [True]])}, [2])).shape
        torch.Size([2])
        >>> ended_episode(TensorDict({("next", "done"): torch.tensor([[False], [False]])}, [2]), "random", "open the door", 2)
        Traceback (most recent call last):
        ...
        RuntimeError: a random episode of 'open the door' did not end within its 2 steps: make its env with max_episode_steps=2
    """
    if not bool(rollout.get(("next", keys.DONE))[-1].any()):
        steps = limit or rollout.shape[0]
        raise RuntimeError(f"a {mode} episode of {task!r} did not end within its {steps} steps: make its env with max_episode_steps={steps}")
    return rollout


def episode_seed(seed: int, task_index: int, mode: str, episode: int) -> int:
    """The layout seed of one episode (``mode``: ``"random"``, ``"video"`` or ``"eval"``): a hash of its coordinates
    (no shared stream), so it does not depend on the episodes before it or on the worker that runs it.

    Examples:
        >>> episode_seed(0, 0, "random", 3) == episode_seed(0, 0, "random", 3) != episode_seed(0, 0, "video", 3)
        True
    """
    if mode not in _SEED_MODES:
        raise ValueError(f"mode={mode!r} must be one of {_SEED_MODES}")
    return int(np.random.SeedSequence([seed, task_index, _SEED_MODES.index(mode), episode]).generate_state(1)[0])


@dataclass
class ModeStats:
    """Counts of one collection mode for one task (``VideoGuidedCollector.stats[task][mode]``).

    Examples:
        >>> s = ModeStats(episodes=4, frames=480, successes=1)
        >>> s.success_rate
        0.25
    """

    episodes: int = 0
    frames: int = 0
    successes: int = 0
    #: (train iteration, success) of each episode, for the exploration curve
    history: list[tuple[int, bool]] = field(default_factory=list)

    @property
    def success_rate(self) -> float:
        return self.successes / self.episodes if self.episodes else 0.0


class VideoGuidedCollector:
    """Alternates random and video-guided collection into one shared replay buffer.

    Args:
        make_envs: task text -> a callable building that task's env (``make_metaworld_env`` or
            ``make_gym_env`` with the episode length as its step limit).
        video_model: any :class:`~torchrl_vg.video.VideoModel`.
        policy: the goal-conditioned policy that acts in video-guided episodes: reads
            ``"pixels"``, ``"goal_pixels"`` (and ``"is_init"``), writes ``"action"`` (e.g.
            ``ema.module.as_multistep()``). Its weights are read at every rollout (with
            :class:`~torchrl_vg.modules.PolicyEMA`, read ``ema.module`` before :meth:`step` so that
            the averaged weights are copied in).
        buffer: the replay buffer (two pools: ``random_fraction`` set).

    Keyword Args:
        make_video_envs: task text -> the env of video-guided episodes, when they are longer than
            the random ones (their step limit ``video_episode_steps``); ``None``: ``make_envs``.
        episode_steps: steps per random episode (the envs' step limit; 120 in the paper).
        video_episode_steps: steps per video-guided episode (``None``: ``episode_steps``). The
            release follows the whole plan: 7 frames x 4-6 policy calls x 8 actions = 224-336
            steps, so a 120-step episode would stop at the plan's third frame; when the plan is used
            up before the end, the transform replans from the latest frame.
        n_random_init, n_random_extra, random_every, video_every: the schedule (see module doc);
            ``video_every=0`` never collects video-guided episodes (the no-video ablation),
            ``n_random_extra=0`` no extra random ones.
        random_policy: builds each task's random policy (a :data:`RandomPolicyFactory`):
            called as ``random_policy(env.action_spec, seed=..., **random_policy_kwargs)`` once per
            task. Default :class:`ChunkedRandomPolicy` (continuous, bounded actions);
            :class:`DiscreteChunkedRandomPolicy` for discrete ones (object navigation). The policy
            reads ``"is_init"`` and writes ``"action"``; its random state is resumed from a
            checkpoint when it keeps it in a ``generator`` attribute (a ``torch.Generator``).
        random_policy_kwargs: keyword arguments of ``random_policy`` (for :class:`ChunkedRandomPolicy`:
            chunk_len, sigma, low, high, gripper_dims; for :class:`DiscreteChunkedRandomPolicy`:
            chunk_len, probs).
        steps_per_subgoal: env steps per plan frame in video-guided episodes.
        seed: seeds every episode (:func:`episode_seed`): layouts, random draws, subgoal budgets, policy noise.
        num_workers: worker processes for random episodes and a multi-task run's video-guided ones (an int, or
            ``"auto"``: the cores this process may use), capped by the episodes asked for at once; 1 runs them in
            this process. For more than one, the env factories, video model and policies must pickle
            (``functools.partial`` of an env factory). The random policy must have ``seed_envs`` (both random
            policies here do).

    Examples:
        >>> import functools
        >>> from torchrl_vg.data import HindsightReplayBuffer
        >>> from torchrl_vg.envs import make_metaworld_env
        >>> from torchrl_vg.modules import ChunkedDiffusionActor
        >>> from torchrl_vg.video import OracleVideoModel
        >>> make = functools.partial(make_metaworld_env, "door-open-v3", image_size=16, max_episode_steps=10, sim_state=True, state="full")
        >>> actor = ChunkedDiffusionActor(make().action_spec, image_size=16, horizon=4, n_action_steps=2, preset="small")
        >>> buffer = HindsightReplayBuffer({"random": 20, "video": 20}, horizon=4, random_fraction=0.3, max_episode_steps=10)
        >>> collector = VideoGuidedCollector({"open the door": make}, OracleVideoModel(image_size=16), actor.as_multistep(), buffer,
        ...     episode_steps=10, n_random_init=2, n_random_extra=1, random_every=2, video_every=1, steps_per_subgoal=3)
        >>> collector.bootstrap(progress=False)
        >>> collector.step(1), collector.step(2)
        ({'random': 0, 'video': 1}, {'random': 1, 'video': 1})
        >>> buffer.stats()["pools"]["random"]["episodes"], buffer.stats()["pools"]["video"]["episodes"]
        (3, 2)
        >>> collector.shutdown()

        Discrete actions (object navigation, with its oracle) take the discrete random policy:

        >>> from torchrl.data import Categorical
        >>> from torchrl_vg.envs.objectnav import ObjectNavOracle, make_objectnav_env
        >>> from torchrl_vg.exploration import DiscreteChunkedRandomPolicy
        >>> from torchrl_vg.modules import GoalConditionedMLPActor
        >>> makers = {"go to the red box": functools.partial(make_objectnav_env, "studio", "red box", image_size=32, max_episode_steps=8, sim_state=True)}
        >>> actor = GoalConditionedMLPActor(Categorical(4), image_size=32, discrete=True, encoder="small")
        >>> buffer = HindsightReplayBuffer({"random": 10, "video": 10}, horizon=1, random_fraction=0.3, max_episode_steps=8)
        >>> collector = VideoGuidedCollector(makers, ObjectNavOracle(image_size=32), actor, buffer, episode_steps=8,
        ...     n_random_init=2, steps_per_subgoal=2, random_policy=DiscreteChunkedRandomPolicy, random_policy_kwargs={"chunk_len": 1})
        >>> collector.bootstrap(progress=False)
        >>> collector.collect("video")
        >>> buffer.stats()["pools"]["random"]["episodes"], buffer.stats()["pools"]["video"]["episodes"]
        (2, 1)
        >>> collector.shutdown()
    """

    def __init__(
        self,
        make_envs: Mapping[str, Callable[[], EnvBase]],
        video_model: VideoModel,
        policy: TensorDictModuleBase,
        buffer: HindsightReplayBuffer,
        *,
        make_video_envs: Mapping[str, Callable[[], EnvBase]] | None = None,
        episode_steps: int = 120,
        video_episode_steps: int | None = None,
        n_random_init: int = 200,
        n_random_extra: int = 10,
        random_every: int = 500,
        video_every: int = 200,
        random_policy: RandomPolicyFactory = ChunkedRandomPolicy,
        random_policy_kwargs: Mapping | None = None,
        steps_per_subgoal: int | tuple[int, int] = (32, 48),
        seed: int = 0,
        num_workers: int | str = 1,
    ) -> None:
        if buffer.random_fraction is None:
            raise ValueError("the buffer must keep random and video pools: HindsightReplayBuffer(..., random_fraction=0.3)")
        if not (isinstance(episode_steps, int) and episode_steps >= 1):
            raise ValueError(f"episode_steps={episode_steps!r} must be a positive int")
        video_episode_steps = episode_steps if video_episode_steps is None else video_episode_steps
        if not (isinstance(video_episode_steps, int) and video_episode_steps >= 1):
            raise ValueError(f"video_episode_steps={video_episode_steps!r} must be a positive int")
        if make_video_envs is None:
            if video_episode_steps != episode_steps:
                raise ValueError(
                    f"video_episode_steps={video_episode_steps} differs from episode_steps={episode_steps}: pass make_video_envs, "
                    f"env factories with max_episode_steps={video_episode_steps}"
                )
            make_video_envs = make_envs
        elif set(make_video_envs) != set(make_envs):
            raise ValueError(f"make_video_envs has tasks {sorted(make_video_envs)} but make_envs has {sorted(make_envs)}: give the same tasks")
        for name, value in (("n_random_init", n_random_init), ("n_random_extra", n_random_extra), ("random_every", random_every),
                            ("video_every", video_every)):
            if not (isinstance(value, int) and value >= 0):
                raise ValueError(f"{name}={value!r} must be an int >= 0 (0: never)")
        if not callable(random_policy):
            raise TypeError(
                f"random_policy={random_policy!r} must build a policy: a class or function called as "
                "random_policy(action_spec, seed=..., **random_policy_kwargs), e.g. DiscreteChunkedRandomPolicy"
            )
        self.num_workers = resolve_num_workers(num_workers, max(1, n_random_init, n_random_extra))
        self.buffer = buffer
        #: steps per episode of each mode (the batch size of its TorchRL collector)
        self.episode_steps = {"random": episode_steps, "video": video_episode_steps}
        self.n_random_init, self.n_random_extra = n_random_init, n_random_extra
        self.random_every, self.video_every = random_every, video_every
        self.tasks = list(make_envs)
        self.seed = seed
        self._seeders: dict[tuple[str, str], PixelTaskWrapper | None] = {}
        self.stats = {task: {"random": ModeStats(), "video": ModeStats()} for task in self.tasks}
        #: per task, the step of each recent video-guided episode's first success (-1: none), newest last
        self.success_steps = {task: collections.deque(maxlen=1024) for task in self.tasks}
        self._envs: dict[tuple[str, str], EnvBase] = {}
        self._policies: dict[tuple[str, str], TensorDictModuleBase] = {}
        self.random_policies: dict[str, TensorDictModuleBase] = {}
        self.transforms: dict[str, VideoSubgoalTransform] = {}
        for i, (task, make_env) in enumerate(make_envs.items()):
            random_env = TransformedEnv(make_env(), InitTracker())
            random_env.set_seed(seed + 1000 * i)
            policy_r = random_policy(random_env.action_spec, seed=seed + 1000 * i, **dict(random_policy_kwargs or {}))
            if not callable(getattr(policy_r, "seed_envs", None)):
                raise TypeError(
                    f"the random policy {type(policy_r).__name__} has no seed_envs(rows -> seeds): episodes could not be seeded one "
                    "by one; give it one (as ChunkedRandomPolicy has)"
                )
            self.random_policies[task] = policy_r
            transform = VideoSubgoalTransform(video_model, steps_per_subgoal=steps_per_subgoal, tasks=[task], seed=seed + 1000 * i + 1)
            transform.planned_resets = 0  # only the reset collect_episode asks for plans (it allows one); any other plans nothing
            self.transforms[task] = transform
            video_env = TransformedEnv(make_video_envs[task](), Compose(InitTracker(), transform))
            video_env.set_seed(seed + 1000 * i + 500)
            for mode, env, pol in (("random", random_env, policy_r), ("video", video_env, policy)):
                self._seeders[task, mode] = find_pixel_wrapper(env)
                self._envs[task, mode], self._policies[task, mode] = env, pol
        self.iteration = 0
        #: set by :meth:`shutdown`: the envs are closed
        self.closed = False
        self.policy, self.video_model = policy, video_model
        self._weights: WeightsFile | None = None  # the weights handed to the workers for video-guided episodes
        self._weights_version = 0  # the version of a WeightsFile this collector's policy holds (a worker's)
        #: the worker processes (``num_workers`` > 1): random episodes, and video-guided ones of several tasks at a time;
        #: each builds this collector with one worker
        self.workers: EpisodeWorkers | None = None
        if self.num_workers > 1:
            self.workers = EpisodeWorkers(functools.partial(
                VideoGuidedCollector, dict(make_envs), video_model, policy, EpisodeInbox(), make_video_envs=dict(make_video_envs),
                episode_steps=episode_steps, video_episode_steps=video_episode_steps, n_random_init=n_random_init,
                n_random_extra=n_random_extra, random_every=random_every, video_every=video_every, random_policy=random_policy,
                random_policy_kwargs=random_policy_kwargs, steps_per_subgoal=steps_per_subgoal, seed=seed, num_workers=1,
            ), self.num_workers)

    def collect_episode(self, task: str, mode: str, index: int, weights: tuple[str, int] | None = None) -> TensorDictBase:
        """Episode ``index`` of ``task`` in ``mode`` (``"random"`` or ``"video"``), seeded by its coordinates alone
        (:func:`episode_seed`), returned and not stored: the same call gives the same episode on any collector
        built with the same arguments (a worker's, a Ray worker's, a resumed run's). It runs in this process.
        ``weights``: ``(path, version)`` of a :class:`~torchrl_vg.collectors.episode_workers.WeightsFile`, loaded
        into this collector's policy and video model first when newer than the last one loaded (a worker's copy).

        Examples:
            >>> import functools
            >>> from torchrl_vg.envs import make_metaworld_env
            >>> from torchrl_vg.modules import ChunkedDiffusionActor
            >>> from torchrl_vg.video import OracleVideoModel
            >>> from torchrl_vg.data import HindsightReplayBuffer
            >>> make = functools.partial(make_metaworld_env, "door-open-v3", image_size=16, max_episode_steps=6, sim_state=True, state="full")
            >>> actor = ChunkedDiffusionActor(make().action_spec, image_size=16, horizon=4, n_action_steps=2, preset="small")
            >>> buffer = HindsightReplayBuffer({"random": 4, "video": 4}, horizon=4, random_fraction=0.3, max_episode_steps=6)
            >>> collector = VideoGuidedCollector({"open the door": make}, OracleVideoModel(image_size=16), actor.as_multistep(), buffer, episode_steps=6)
            >>> a, b = collector.collect_episode("open the door", "random", 3), collector.collect_episode("open the door", "random", 3)
            >>> torch.equal(a["pixels"], b["pixels"]) and torch.equal(a["action"], b["action"])
            True
            >>> collector.shutdown()
        """
        self._check_open()
        if mode not in _MODES:
            raise ValueError(f"mode={mode!r} must be 'random' or 'video'")
        if task not in self.tasks:
            raise ValueError(f"task={task!r} is not one of this collector's tasks {self.tasks}")
        if weights is not None:
            self._weights_version = read_weights(weights[0], weights[1], self._weights_version, policy=self.policy,
                                                 video_model=video_module(self.video_model))
        key = (task, mode)
        seed = episode_seed(self.seed, self.tasks.index(task), mode, index)
        if self._seeders[key] is not None:
            self._seeders[key].seed_next_reset(seed)
        (self.random_policies[task] if mode == "random" else self.transforms[task]).seed_envs({0: seed})
        if mode == "video":  # this episode's reset plans
            self.transforms[task].planned_resets = 1
        env, policy = self._envs[key], self._policies[key]
        cuda = list(range(torch.cuda.device_count())) if torch.cuda.is_initialized() else []
        with torch.random.fork_rng(devices=cuda), torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            torch.manual_seed(seed)  # the acting policy's noise: this episode's; the learner's streams left as they were
            # one episode: from the seeded reset to its first done (no reset after it, no steps past it)
            batch = env.rollout(self.episode_steps[mode], policy, tensordict=env.reset(), auto_reset=False, break_when_any_done=True)
        return ended_episode(batch, mode, task, self.episode_steps[mode])  # (raises if the env's step limit is longer)

    def _check_open(self) -> None:
        if self.closed:
            raise RuntimeError("this collector is shut down (its envs are closed: a trainer closes them before its final evaluation); "
                               "build a new one, or resume the run (resume=true) with a larger budget to collect more")

    def _collect(self, task: str, mode: str, n_episodes: int, progress: bool = False) -> None:
        stats = self.stats[task][mode]
        bar = tqdm(total=n_episodes, desc=f"{mode} episodes of {task!r}", disable=not progress, leave=False)
        done = 0
        while done < n_episodes:
            if mode == "random" and self.workers is not None:  # a batch at a time: the buffer gets them in index order
                batch = range(stats.episodes, stats.episodes + min(self.num_workers, n_episodes - done))
                episodes = self.workers.map([(task, "random", k) for k in batch])
            else:
                episodes = [self.collect_episode(task, mode, stats.episodes)]
            for episode in episodes:
                self.store(task, mode, episode)
            done += len(episodes)
            bar.update(len(episodes))
        bar.close()

    def _collect_video(self, n_episodes: int, progress: bool = False) -> None:
        """``n_episodes`` video-guided episodes per task: on the workers when there are several tasks (with this
        collector's policy and video model weights of now, written once), else in this process; stored task by task,
        as one process stores them."""
        if self.workers is None or len(self.tasks) == 1:
            for task in self.tasks:
                self._collect(task, "video", n_episodes, progress=progress)
            return
        if self._weights is None:
            self._weights = WeightsFile()
        weights = (str(self._weights.path), self._weights.write(policy=self.policy, video_model=video_module(self.video_model)))
        requests = [(task, "video", self.stats[task]["video"].episodes + k, weights) for task in self.tasks for k in range(n_episodes)]
        for (task, *_), episode in zip(requests, self.workers.map(requests)):
            self.store(task, "video", episode)

    def store(self, task: str, mode: str, episode: TensorDictBase) -> None:
        """Writes one whole episode of ``task`` (from :meth:`collect_episode`, here or on a worker) to the buffer's
        ``mode`` pool and counts it (episodes, frames, successes at this iteration)."""
        self.buffer.extend(episode, source=mode, task=task)
        flags = episode.get(("next", keys.SUCCESS)).reshape(-1)
        success = bool(flags.any())
        if mode == "video":  # where it first succeeded, for a refiner that keeps the episode up to there
            self.success_steps[task].append(int(flags.nonzero()[0, 0]) if success else -1)
        stats = self.stats[task][mode]
        stats.episodes += 1
        stats.frames += episode.numel()
        stats.successes += int(success)
        stats.history.append((self.iteration, success))

    def bootstrap(self, progress: bool = True) -> None:
        """The initial random episodes (``n_random_init`` per task), with a progress bar."""
        self._check_open()
        for task in self.tasks:
            logger.info("collecting %d random episodes of %r", self.n_random_init, task)
            self._collect(task, "random", self.n_random_init, progress=progress)

    def collect(self, mode: str, n_episodes: int = 1) -> None:
        """Collects ``n_episodes`` episodes of ``mode`` (``"random"`` or ``"video"``) per task, off schedule."""
        self._check_open()
        if mode not in _MODES:
            raise ValueError(f"mode={mode!r} must be 'random' or 'video'")
        if mode == "video":
            self._collect_video(n_episodes)
            return
        for task in self.tasks:
            self._collect(task, mode, n_episodes)

    def step(self, iteration: int) -> dict[str, int]:
        """Collects what the schedule asks for at train ``iteration``; returns episodes per mode."""
        self._check_open()
        self.iteration = iteration
        done = {"random": 0, "video": 0}
        if self.video_every and iteration % self.video_every == 0:
            self._collect_video(1)
            done["video"] += len(self.tasks)
        if self.n_random_extra and self.random_every and iteration % self.random_every == 0:
            for task in self.tasks:
                self._collect(task, "random", self.n_random_extra)
                done["random"] += self.n_random_extra
        return done

    def summary(self) -> dict[str, dict[str, float]]:
        """Per task and mode: episodes, frames, success rate."""
        return {
            task: {f"{mode}_{k}": v for mode, s in modes.items() for k, v in (("episodes", s.episodes), ("frames", s.frames), ("success_rate", s.success_rate))}
            for task, modes in self.stats.items()
        }

    def state_dict(self) -> dict:
        if self.closed:
            return self._final_state
        return {
            "iteration": self.iteration,
            "stats": {t: {m: [s.episodes, s.frames, s.successes, [list(h) for h in s.history]] for m, s in modes.items()} for t, modes in self.stats.items()},
            "random_generators": {t: g.get_state() for t, g in self._random_generators().items()},
            "subgoal_generators": {t: tr.generator.get_state() for t, tr in self.transforms.items()},
        }

    def load_state_dict(self, state: Mapping) -> None:
        if self.closed:
            raise RuntimeError("this collector is shut down: load a checkpoint into a new one (its state_dict is kept as it was)")
        self.iteration = int(state["iteration"])
        for task, modes in state["stats"].items():
            for mode, (episodes, frames, successes, history) in modes.items():
                self.stats[task][mode] = ModeStats(episodes, frames, successes, [(int(i), bool(s)) for i, s in history])
        generators = self._random_generators()
        for task, g in state["random_generators"].items():
            if task not in generators:
                raise ValueError(f"the checkpoint holds a random generator for {task!r}, whose random policy has none: build it with the same random_policy")
            generators[task].set_state(g)
        for task, g in state["subgoal_generators"].items():
            self.transforms[task].generator.set_state(g)

    def _random_generators(self) -> dict[str, torch.Generator]:
        """Task -> its random policy's ``generator`` (policies without one are left out of checkpoints)."""
        return {t: g for t, p in self.random_policies.items() if isinstance(g := getattr(p, "generator", None), torch.Generator)}

    def shutdown(self) -> None:
        """Closes the envs and stops the random episodes' worker processes; the
        collector collects nothing after it (:attr:`closed`), but its :meth:`summary` and :meth:`state_dict` stay."""
        if not self.closed:
            self._final_state = self.state_dict()  # what a checkpoint of the shut-down collector holds (nothing changes after)
        self.closed = True
        for env in self._envs.values():
            if not env.is_closed:
                env.close()
        # every reference to the envs dropped, so that their simulators and renderers are freed (a LIBERO env holds
        # over a gigabyte; a trainer shuts the collector down before building the final evaluation's envs)
        self._envs.clear()
        self._policies.clear()
        self._seeders.clear()
        self.transforms.clear()
        gc.collect()
        if self.workers is not None:
            self.workers.shutdown()
            self.workers = None
        if self._weights is not None:
            self._weights.close()
            self._weights = None
