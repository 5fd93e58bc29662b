"""Evaluation as the paper reports it: success rate over episodes with fresh layouts from fixed seeds.

The video model plans from the first frame; when a plan is used up it plans again from the latest
frame; an episode ends at the first success or at the step limit. The episodes can run on parallel env
workers (``num_workers``: TorchRL ``ParallelEnv`` processes), each episode seeded on its own so that the
worker count does not change which episodes are played. Results are a JSON-able dict,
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
from torchrl.envs.utils import step_mdp
from tqdm.auto import tqdm

from torchrl_vg import keys
from torchrl_vg.collectors.env_workers import make_batched_env, resolve_num_workers
from torchrl_vg.collectors.video_guided_collector import episode_seed
from torchrl_vg.envs.transforms.video_subgoal import VideoSubgoalTransform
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
) -> dict:
    """Success rate of ``policy`` following ``video_model``'s plans on ``n_episodes`` episodes.

    The episodes run on ``num_workers`` env workers (TorchRL ``ParallelEnv`` processes; one: this
    process): an episode that ends (first success or step limit) frees its worker for the next one, and
    the plans of envs that reset together are generated in one batched ``generate`` call.

    Seeding: episode ``i`` gets its layout from ``episode_seed(seed, 0, "eval", i)`` (a seed of its own
    reset) and its own generator for its subgoal budgets and, when it plans alone, the video model's
    sampling (``VideoSubgoalTransform.seed_envs``); so the same ``seed`` gives the same episodes whatever
    the worker count, and a deterministic policy the same successes. Only the policy's own sampling noise
    (and a stochastic video model's when several envs plan in one call) depends on the batching.
    This holds for one worker too, so a ``seed`` gives other layouts than before per-episode seeding came
    in (one env seeded once with ``seed``, then reset ``n_episodes`` times).

    Args:
        policy: reads ``"pixels"``, ``"goal_pixels"`` (and ``"is_init"``), writes ``"action"``; it sees a
            batch of ``num_workers`` envs (a finished env's row is left still: not stepped).
        make_env: builds the task's env; it must pickle for ``num_workers > 1`` (a ``functools.partial``
            of an env factory) and take ``reset(seed=...)`` (every torchrl_vg factory does).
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
        num_workers: env workers, an int >= 1 or ``"auto"`` (the cores this process may use), capped
            by ``n_episodes``.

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
    workers = resolve_num_workers(num_workers, n_episodes)
    transform = VideoSubgoalTransform(video_model, steps_per_subgoal=steps_per_subgoal, tasks=[task_text], seed=seed)
    env = TransformedEnv(make_batched_env(make_env, workers), Compose(InitTracker(), transform))
    seeds = [episode_seed(seed, 0, "eval", i) for i in range(n_episodes)]
    out = Path(out_dir) if out_dir is not None else None
    with tqdm(total=n_episodes, desc=f"eval {task_text}", disable=not progress) as bar:
        try:
            episodes = _run_episodes(env, transform, policy, seeds, max_steps=max_steps, n_record=n_videos if out is not None else 0, bar=bar)
        finally:
            env.close()
    for i, (success, _, goals, frames) in enumerate(episodes[:n_videos] if out is not None else []):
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
    logger.info("eval %r: %d/%d successes (%d env workers)", task_text, sum(successes), n_episodes, workers)
    return result


def _run_episodes(
    env: EnvBase, transform: VideoSubgoalTransform, policy: TensorDictModuleBase, seeds: list[int], *, max_steps: int, n_record: int, bar
) -> list[tuple[bool, int, list, list]]:
    """Episode ``i`` (layout seed ``seeds[i]``) on the batched ``env``'s free workers, each to its first success, its end or
    ``max_steps``: ``(success, steps, goal frames, frames)`` per episode in order (frames only for the first ``n_record``).

    A worker whose episode ends starts the next one (a partial reset seeded for it); once none is left, its row is
    left still (TorchRL's partial step ``"_step"``), so it neither changes its result nor steps a finished env."""
    n, workers = len(seeds), env.batch_size[0]
    episode = list(range(workers))  # the episode each worker runs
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
