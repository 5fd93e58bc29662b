"""Evaluation episodes one at a time, in this process or on worker processes kept across evaluations.

An evaluation episode is fixed by its seed alone: the seed picks the layout (the env's reset), the plan's budgets and
sampling (the subgoal transform's generator for the episode) and the policy's own sampling noise (torch's global
generator, set for the episode and put back after it). So :class:`EpisodeEvaluator` gives the same episode in this
process and on any worker, and an evaluation split across :class:`EvaluationWorkers` the same successes and episode
lengths as one played here, whatever the worker count (``tests/evaluation/test_evaluation_workers.py``).

Why whole episodes on workers, not TorchRL's ``ParallelEnv``: ``ParallelEnv`` steps its envs in lockstep with the
policy in the parent, one synchronisation per step, and its parent spin-polls; on the 2-core machine this project is
measured on, 2 such workers took 1.88x the time of one (``bench/parallel_eval.py``). Episode workers send each episode
back once. The lockstep path stays in :func:`~torchrl_vg.evaluation.evaluate` (``lockstep=True``) for a policy and a
video model on a GPU, where planning and acting for every env in one batched call is what counts.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import Compose, EnvBase, InitTracker, TransformedEnv
from torchrl.envs.utils import step_mdp

from torchrl_vg import keys
from torchrl_vg.collectors.env_workers import make_batched_env
from torchrl_vg.collectors.episode_workers import EpisodeWorkers, WeightsFile, read_weights
from torchrl_vg.envs.transforms.video_subgoal import VideoSubgoalTransform
from torchrl_vg.video_model import VideoModel, video_module

Episode = tuple  # (success, steps, goal frames, frames): the frames only for a recorded episode


class EpisodeEvaluator:
    """Plays evaluation episodes one at a time: an env per task (built at its first episode, with the video model's
    :class:`~torchrl_vg.envs.transforms.VideoSubgoalTransform`), ``policy`` acting, each episode seeded by its seed alone.

    Args:
        make_envs: task text -> env factory (its envs take ``reset(seed=...)``, as every torchrl_vg factory's).
        video_model: any :class:`~torchrl_vg.video.VideoModel`.
        policy: reads ``"pixels"``, ``"goal_pixels"`` (and ``"is_init"``), writes ``"action"``.

    Keyword Args:
        weights: a file that :meth:`EvaluationWorkers.sync` writes (``{"policy", "video_model"}`` state dicts): read
            before an episode whose ``version`` is newer than the last read. ``None``: the objects are used as given.

    Examples:
        >>> import functools
        >>> from torchrl_vg.data import ScriptedExpertPolicy
        >>> from torchrl_vg.envs import make_metaworld_env
        >>> from torchrl_vg.video import OracleVideoModel
        >>> make = functools.partial(make_metaworld_env, "handle-press", image_size=32, state="full", sim_state=True)
        >>> player = EpisodeEvaluator({"press the handle down": make}, OracleVideoModel(image_size=32), ScriptedExpertPolicy("handle-press"))
        >>> success, steps, goals, frames = player.play("press the handle down", seed=3, max_steps=120, steps_per_subgoal=40)
        >>> success, steps < 120, len(frames)
        (True, True, 0)
        >>> player.close()
    """

    def __init__(self, make_envs: Mapping[str, Callable[[], EnvBase]], video_model: VideoModel, policy: TensorDictModuleBase, *,
                 weights: str | Path | None = None) -> None:
        self.make_envs, self.video_model, self.policy = dict(make_envs), video_model, policy
        self.weights, self.version = weights, 0
        self._envs: dict[tuple, tuple[EnvBase, VideoSubgoalTransform]] = {}

    def _env(self, task: str, steps_per_subgoal) -> tuple[EnvBase, VideoSubgoalTransform]:
        key = (task, steps_per_subgoal)
        if key not in self._envs:
            if task not in self.make_envs:
                raise ValueError(f"task={task!r} is not one of this evaluator's tasks {list(self.make_envs)}")
            transform = VideoSubgoalTransform(self.video_model, steps_per_subgoal=steps_per_subgoal, tasks=[task])
            self._envs[key] = TransformedEnv(make_batched_env(self.make_envs[task], 1), Compose(InitTracker(), transform)), transform
        return self._envs[key]

    def _load(self, version: int) -> None:
        if self.weights is not None:
            self.version = read_weights(self.weights, version, self.version, policy=self.policy, video_model=video_module(self.video_model))

    @torch.no_grad()
    def play(self, task: str, seed: int, max_steps: int, steps_per_subgoal, record: bool = False, version: int = 0) -> Episode:
        """Episode ``seed`` of ``task``: ``(success, steps, goal frames, frames)``, the frames (uint8, the first
        observation's and each step's) only if ``record``; ``version``: the weights file's (see ``weights``)."""
        self._load(version)
        env, transform = self._env(task, steps_per_subgoal)
        cuda = list(range(torch.cuda.device_count())) if torch.cuda.is_initialized() else []
        with torch.random.fork_rng(devices=cuda):  # the policy's noise: this episode's; the caller's streams left as they were
            torch.manual_seed(seed)
            return _run_episodes(env, transform, self.policy, [seed], max_steps=max_steps, n_record=int(record))[0]

    def close(self) -> None:
        """Closes the envs built so far."""
        for env, _ in self._envs.values():
            env.close()
        self._envs.clear()


def _cpu_copy(obj):
    """What a worker process gets: a copy with its weights on the CPU (a module, or a video model wrapping one); a
    model without weights as it is (it is pickled anyway)."""
    if video_module(obj) is None:
        return obj
    duplicate = copy.deepcopy(obj)
    video_module(duplicate).to("cpu")
    return duplicate


class EvaluationWorkers:
    """``num_workers`` processes, each an :class:`EpisodeEvaluator` with its own CPU copy of the policy and the video
    model, kept across evaluations: start them once per run, then for each evaluation :meth:`sync` the weights (one file
    written, read once by each worker) and :meth:`play` the episodes. A worker that dies is replaced and its episodes are
    played again (:class:`~torchrl_vg.collectors.EpisodeWorkers`); the same seeds give the same episodes.

    Args:
        make_envs: task text -> env factory; it must pickle (a ``functools.partial`` of an env factory).
        video_model: the video model (a module is copied to the CPU: the workers' copies are refreshed by :meth:`sync`).
        policy: the acting policy (copied the same way).
        num_workers: worker processes.

    Keyword Args:
        threads: torch threads per worker (default: the cores this process may use, shared by the workers).

    Examples:
        >>> import functools
        >>> from torchrl_vg.data import ScriptedExpertPolicy
        >>> from torchrl_vg.envs import make_metaworld_env
        >>> from torchrl_vg.video import OracleVideoModel
        >>> make = functools.partial(make_metaworld_env, "handle-press", image_size=32, state="full", sim_state=True)
        >>> policy, oracle = ScriptedExpertPolicy("handle-press"), OracleVideoModel(image_size=32)
        >>> workers = EvaluationWorkers({"press the handle down": make}, oracle, policy, 2)
        >>> workers.sync(policy, oracle)
        >>> [success for success, *_ in workers.play([("press the handle down", s, 120, 40) for s in (1, 2, 3)])]
        [True, True, True]
        >>> workers.shutdown()
    """

    def __init__(self, make_envs: Mapping[str, Callable[[], EnvBase]], video_model: VideoModel, policy: TensorDictModuleBase,
                 num_workers: int, *, threads: int | None = None) -> None:
        self.tasks = list(make_envs)
        self._weights = WeightsFile()
        self.path = self._weights.path
        make_worker = functools.partial(EpisodeEvaluator, dict(make_envs), _cpu_copy(video_model), _cpu_copy(policy), weights=self.path)
        self.workers = EpisodeWorkers(make_worker, num_workers, method="play", threads=threads)
        self.num_workers = num_workers

    @property
    def version(self) -> int:
        """How many times :meth:`sync` wrote the weights."""
        return self._weights.version

    def sync(self, policy: TensorDictModuleBase, video_model: VideoModel) -> None:
        """Writes ``policy``'s and ``video_model``'s weights (its module's: :func:`~torchrl_vg.video_model.video_module`)
        for the workers' next episodes."""
        self._weights.write(policy=policy, video_model=video_module(video_model))

    def play(self, requests: Sequence[tuple], *, on_episode: Callable[[int, Episode], None] | None = None) -> list[Episode]:
        """:meth:`EpisodeEvaluator.play` for each ``(task, seed, max_steps, steps_per_subgoal[, record])``, on the
        workers with the weights of the last :meth:`sync`; the episodes in request order (``on_episode(i, episode)``
        as each is collected)."""
        if self.version == 0:
            raise RuntimeError("EvaluationWorkers.play before sync: call sync(policy, video_model) first, so the workers play the weights meant")
        padded = [(*r, False)[:5] if len(r) == 4 else tuple(r) for r in requests]
        return self.workers.map([(*r, self.version) for r in padded], on_answer=on_episode)

    def pids(self) -> list[int]:
        """The worker processes' ids."""
        return self.workers.pids()

    def shutdown(self) -> None:
        """Stops the workers and removes the weights file."""
        self.workers.shutdown()
        self._weights.close()


def _run_episodes(
    env: EnvBase, transform: VideoSubgoalTransform, policy: TensorDictModuleBase, seeds: list[int], *, max_steps: int, n_record: int,
    bar=None,
) -> list[Episode]:
    """Episode ``i`` (layout seed ``seeds[i]``) on the batched ``env``'s free rows, each to its first success, its end or
    ``max_steps``: ``(success, steps, goal frames, frames)`` per episode in order (frames only for the first ``n_record``).

    A row whose episode ends starts the next one (a partial reset seeded for it); once none is left, it is left still
    (TorchRL's partial step ``"_step"``), so it neither changes its result nor steps a finished env. ``bar``: a progress
    bar updated per episode."""
    n, workers = len(seeds), env.batch_size[0]
    episode = list(range(workers))  # the episode each row runs
    steps = [0] * workers
    active = torch.ones(workers, dtype=torch.bool)
    results: list = [None] * n
    frames: dict[int, tuple[list, list]] = {i: ([], []) for i in range(min(n_record, n))}
    transform.seed_envs({w: seeds[w] for w in range(workers)})
    td = env.reset(list_of_kwargs=[{"seed": seeds[w]} for w in range(workers)])
    _record(frames, episode, td, range(workers))
    next_episode = workers
    while bool(active.any()):
        td = policy(td)
        td.set("_step", active.reshape(workers, 1).clone())
        td = env.step(td)
        nxt = td.get("next")
        success, done = nxt.get(keys.SUCCESS).reshape(workers, -1).any(-1), nxt.get(keys.DONE).reshape(workers, -1).any(-1)
        stepped = active.nonzero().flatten().tolist()
        _record(frames, episode, nxt, stepped)
        restart = []
        for w in stepped:
            steps[w] += 1
            if bool(success[w]) or bool(done[w]) or steps[w] >= max_steps:
                results[episode[w]] = (bool(success[w]), steps[w], *frames.get(episode[w], ([], [])))
                if bar is not None:
                    bar.update(1)
                if next_episode < n:
                    episode[w], steps[w], next_episode = next_episode, 0, next_episode + 1
                    restart.append(w)
                else:
                    active[w] = False
        td = step_mdp(td)
        td.pop("_step", None)
        if restart:
            reset = torch.zeros(workers, 1, dtype=torch.bool)
            reset[restart] = True
            td.set("_reset", reset)
            transform.seed_envs({w: seeds[episode[w]] for w in restart})
            td = env.reset(td, list_of_kwargs=[{"seed": seeds[episode[w]]} if w in restart else {} for w in range(workers)])
            td.pop("_reset", None)
            _record(frames, episode, td, restart)
    return results


def _record(frames: dict[int, tuple[list, list]], episode: list[int], td, rows) -> None:
    """Appends the goal and observed frames of ``rows`` to their episodes' lists (the recorded episodes only)."""
    for w in rows:
        if episode[w] in frames:
            goals, seen = frames[episode[w]]
            goals.append(td.get(keys.GOAL_PIXELS)[w].clone())
            seen.append(td.get(keys.PIXELS)[w].clone())
