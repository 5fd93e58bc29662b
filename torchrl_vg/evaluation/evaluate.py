"""Evaluation as the paper reports it: success rate over episodes with fresh layouts from fixed seeds.

The video model plans from the first frame; when a plan is used up it plans again from the latest
frame; an episode ends at the first success or at the step limit. The episodes can run on worker processes
(``num_workers``, or ``workers`` kept across evaluations: :mod:`torchrl_vg.evaluation.evaluation_workers`), each
episode seeded on its own so that the worker count does not change which episodes are played. Results are a JSON-able dict,
side-by-side videos (imagined subgoal | executed rollout) of a few episodes, and plots of success
rate against training iterations and environment frames.
"""

from __future__ import annotations

import json
import logging
import statistics
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import Compose, EnvBase, InitTracker, TransformedEnv
from tqdm.auto import tqdm

from torchrl_vg.collectors.env_workers import make_batched_env, resolve_num_workers
from torchrl_vg.collectors.video_guided_collector import episode_seed
from torchrl_vg.envs.transforms.video_subgoal import VideoSubgoalTransform
from torchrl_vg.evaluation.evaluation_workers import EpisodeEvaluator, EvaluationWorkers, _run_episodes
from torchrl_vg.media import write_video
from torchrl_vg.video_model import VideoModel

logger = logging.getLogger(__name__)


@torch.no_grad()
def evaluate(
    policy: TensorDictModuleBase,
    make_env: Callable[[], EnvBase],
    video_model: VideoModel,
    *,
    task_text: str,
    n_episodes: int = 25,
    max_steps: int = 120,
    steps_per_subgoal: int | tuple[int, int] = (32, 48),
    seed: int = 0,
    n_videos: int = 3,
    out_dir: str | Path | None = None,
    progress: bool = True,
    num_workers: int | str = 1,
    workers: EvaluationWorkers | None = None,
    lockstep: bool = False,
) -> dict:
    """Success rate of ``policy`` following ``video_model``'s plans on ``n_episodes`` episodes.

    Seeding: episode ``i`` is fixed by ``episode_seed(seed, 0, "eval", i)`` alone: its layout (the seed of its own
    reset), its subgoal budgets and plan sampling (``VideoSubgoalTransform.seed_envs``) and the policy's sampling noise
    (torch's generator, set for the episode and put back after it: an evaluation leaves the caller's random streams as
    they were). So the same ``seed`` gives the same episodes, and the same successes, whatever the worker count.

    Where the episodes run:

    - ``num_workers=1`` (and no ``workers``): one after another in this process.
    - ``num_workers > 1``: on that many worker processes (:class:`~torchrl_vg.evaluation.EvaluationWorkers`, each with
      its own CPU copy of the policy and the video model), started for this call and stopped after it.
    - ``workers=``: on workers kept across evaluations (a run's: their start-up is paid once); this call writes them
      ``policy``'s and ``video_model``'s weights first.
    - ``lockstep=True``: the ``num_workers`` envs step together (TorchRL ``ParallelEnv``) with the policy and the video
      model in this process, planning and acting for every env in one batched call: for a policy on a GPU. The layouts
      and budgets are seeded as above, but the policy's noise then depends on the batching.

    Args:
        policy: reads ``"pixels"``, ``"goal_pixels"`` (and ``"is_init"``), writes ``"action"``. On workers it must
            pickle (every torchrl_vg policy does) and run on the CPU.
        make_env: builds the task's env; it must pickle for workers (a ``functools.partial`` of an env factory, not a
            lambda) and take ``reset(seed=...)`` (every torchrl_vg factory does).
        video_model: any :class:`~torchrl_vg.video.VideoModel`.

    Keyword Args:
        task_text: the text given to the video model.
        n_episodes: episodes (25 in the paper), each a fresh layout.
        max_steps: the step limit of an episode (the env's own limit still applies: build it with
            ``max_episode_steps >= max_steps``). 120 is the paper's episode length; the release
            (and ``configs/metaworld_door_open.yaml``) follows the whole plan, 7 frames x 40 steps (5 policy
            calls per frame), and a replan from its last frame: ``max_steps=336, steps_per_subgoal=40``.
        steps_per_subgoal: env steps per plan frame (a ``(low, high)`` range: drawn per frame).
        seed: the same seed gives the same layouts and plans' budgets.
        n_videos: the first episodes written as side-by-side videos (plan frame | rollout).
        out_dir: where ``eval.json`` and the videos go (nothing written if ``None``).
        num_workers: worker processes, an int >= 1 or ``"auto"`` (the cores this process may use), capped by
            ``n_episodes``; ignored when ``workers`` is given.
        workers: worker processes kept across evaluations (built with this ``make_env`` under ``task_text``).
        lockstep: step the envs together with the policy in this process (see above).

    Returns:
        ``{"task", "success_rate", "successes", "episode_steps", "n_episodes", "seed"}``, per episode in
        episode order.

    Examples:
        >>> import functools
        >>> from torchrl_vg.data import ScriptedExpertPolicy
        >>> from torchrl_vg.envs import make_metaworld_env
        >>> from torchrl_vg.video import OracleVideoModel
        >>> make = functools.partial(make_metaworld_env, "handle-press", image_size=32, state="full", sim_state=True)
        >>> result = evaluate(ScriptedExpertPolicy("handle-press"), make, OracleVideoModel(image_size=32),
        ...     task_text="press the handle down", n_episodes=2, progress=False)
        >>> result["success_rate"]
        1.0
    """
    for name, value in (("n_episodes", n_episodes), ("max_steps", max_steps)):
        if not (isinstance(value, int) and value >= 1):
            raise ValueError(f"{name}={value!r} must be an int >= 1")
    count = workers.num_workers if workers is not None else resolve_num_workers(num_workers, n_episodes)
    if workers is not None and task_text not in workers.tasks:
        raise ValueError(f"task_text={task_text!r} is not one of the workers' tasks {workers.tasks}: build them with its env factory")
    seeds = [episode_seed(seed, 0, "eval", i) for i in range(n_episodes)]
    out = Path(out_dir) if out_dir is not None else None
    n_record = n_videos if out is not None else 0
    with tqdm(total=n_episodes, desc=f"eval {task_text}", disable=not progress) as bar:
        if lockstep:
            episodes = _lockstep_episodes(policy, make_env, video_model, task_text, seeds, count, max_steps, steps_per_subgoal, seed, n_record, bar)
        elif workers is not None or count > 1:
            own = workers is None
            if own:
                workers = EvaluationWorkers({task_text: make_env}, video_model, policy, count)
            try:
                workers.sync(policy, video_model)
                episodes = workers.play([(task_text, s, max_steps, steps_per_subgoal, i < n_record) for i, s in enumerate(seeds)],
                                        on_episode=lambda i, episode: bar.update(1))
            finally:
                if own:
                    workers.shutdown()
        else:
            player = EpisodeEvaluator({task_text: make_env}, video_model, policy)
            try:
                episodes = []
                for i, s in enumerate(seeds):
                    episodes.append(player.play(task_text, s, max_steps, steps_per_subgoal, record=i < n_record))
                    bar.update(1)
            finally:
                player.close()
    for i, (success, _, goals, frames) in enumerate(episodes[:n_record]):
        side_by_side = torch.cat([torch.stack(goals), torch.stack(frames)], dim=-1)
        write_video(side_by_side, out / f"episode_{i:02d}_{'success' if success else 'failure'}.mp4", fps=10)
    successes = [success for success, *_ in episodes]
    result = {
        "task": task_text,
        "success_rate": sum(successes) / n_episodes,
        "successes": successes,
        "episode_steps": [steps for _, steps, *_ in episodes],
        "n_episodes": n_episodes,
        "seed": seed,
    }
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "eval.json").write_text(json.dumps(result, indent=2))
    where = f"{count} {'lockstep env' if lockstep else 'episode'} workers" if lockstep or workers is not None or count > 1 else "in this process"
    logger.info("eval %r: %d/%d successes (%s)", task_text, sum(successes), n_episodes, where)
    return result


def _lockstep_episodes(policy, make_env, video_model, task_text: str, seeds: list[int], count: int, max_steps: int, steps_per_subgoal,
                       seed: int, n_record: int, bar) -> list:
    """The episodes on ``count`` envs stepped together (TorchRL ``ParallelEnv``; ``SerialEnv`` for one), the policy and
    the video model batched in this process."""
    transform = VideoSubgoalTransform(video_model, steps_per_subgoal=steps_per_subgoal, tasks=[task_text], seed=seed)
    env = TransformedEnv(make_batched_env(make_env, count), Compose(InitTracker(), transform))
    try:
        return _run_episodes(env, transform, policy, seeds, max_steps=max_steps, n_record=n_record, bar=bar)
    finally:
        env.close()


def evaluate_tasks(
    policy: TensorDictModuleBase,
    make_envs: Mapping[str, Callable[[], EnvBase]],
    video_model: VideoModel,
    *,
    out_dir: str | Path | None = None,
    **kwargs,
) -> dict:
    """:func:`evaluate` on every task of ``make_envs`` (task text -> env factory, as the collector's).

    Returns:
        ``{"success_rate": overall, "<task text>": its rate, ...}``; the ``i``-th task's full result
        goes to ``out_dir/task_<i:02d>/eval.json`` with its videos.

    Examples:
        >>> import functools, pathlib, tempfile
        >>> from torchrl_vg.data import ScriptedExpertPolicy
        >>> from torchrl_vg.envs import make_metaworld_env
        >>> from torchrl_vg.video import OracleVideoModel
        >>> make = functools.partial(make_metaworld_env, "handle-press", image_size=32, state="full", sim_state=True)
        >>> with tempfile.TemporaryDirectory() as d:
        ...     rates = evaluate_tasks(ScriptedExpertPolicy("handle-press"), {"press the handle down": make},
        ...         OracleVideoModel(image_size=32), n_episodes=1, n_videos=0, out_dir=d, progress=False)
        ...     sorted(p.name for p in pathlib.Path(d, "task_00").iterdir())
        ['eval.json']
        >>> rates
        {'success_rate': 1.0, 'press the handle down': 1.0}
    """
    rates = {}
    for i, (task, make_env) in enumerate(make_envs.items()):
        sub = None if out_dir is None else Path(out_dir) / f"task_{i:02d}"
        rates[task] = evaluate(policy, make_env, video_model, task_text=task, out_dir=sub, **kwargs)["success_rate"]
    return {"success_rate": sum(rates.values()) / len(rates), **rates}


def mean_std(rates: Sequence[float]) -> tuple[float, float]:
    """``mean +- std`` (population std; 0 for one value) of success rates over seeds or checkpoints.

    Examples:
        >>> mean_std([0.6, 0.8])
        (0.7, 0.1)
    """
    rates = list(rates)
    mean = sum(rates) / len(rates)
    return round(mean, 10), round(statistics.pstdev(rates), 10) if len(rates) > 1 else 0.0


def plot_success_curves(history: Sequence[dict], path: str | Path) -> Path:
    """Plots success rate against training iterations and against env frames.

    Args:
        history: dicts with ``"iteration"``, ``"frames"`` and ``"success_rate"`` (one per evaluation).

    Returns:
        ``path`` (a PNG; its folder is made).

    Examples:
        >>> import tempfile
        >>> history = [{"iteration": 0, "frames": 12000, "success_rate": 0.0}, {"iteration": 1500, "frames": 20640, "success_rate": 0.28}]
        >>> with tempfile.TemporaryDirectory() as d:
        ...     plot_success_curves(history, f"{d}/plots/success_curve.png").stat().st_size > 0
        True
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharey=True)
    for ax, x in zip(axes, ("iteration", "frames")):
        ax.plot([h[x] for h in history], [100 * h["success_rate"] for h in history], marker="o")
        ax.set_xlabel("training iterations" if x == "iteration" else "environment frames")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success rate (%)")
    axes[0].set_ylim(-2, 102)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
