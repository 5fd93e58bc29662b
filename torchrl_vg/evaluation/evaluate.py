"""Evaluation as the paper reports it: success rate over episodes with fresh layouts from fixed seeds.

The video model plans from the first frame; when a plan is used up it plans again from the latest
frame; an episode ends at the first success or at the step limit. Results are a JSON-able dict,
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
) -> dict:
    """Success rate of ``policy`` following ``video_model``'s plans on ``n_episodes`` episodes.

    Args:
        policy: reads ``"pixels"``, ``"goal_pixels"`` (and ``"is_init"``), writes ``"action"``.
        make_env: builds the task's env (its layouts are seeded with ``seed``).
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
        n_videos: episodes written as side-by-side videos (plan frame | rollout).
        out_dir: where ``eval.json`` and the videos go (nothing written if ``None``).

    Returns:
        ``{"task", "success_rate", "successes", "episode_steps", "n_episodes", "seed"}``.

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
    env = TransformedEnv(
        make_env(), Compose(InitTracker(), VideoSubgoalTransform(video_model, steps_per_subgoal=steps_per_subgoal, tasks=[task_text], seed=seed))
    )
    env.set_seed(seed)
    out = Path(out_dir) if out_dir is not None else None
    successes, lengths = [], []
    for episode in tqdm(range(n_episodes), desc=f"eval {task_text}", disable=not progress):
        success, steps, goals, frames = _run_episode(env, policy, max_steps)
        successes.append(success)
        lengths.append(steps)
        if out is not None and episode < n_videos:
            side_by_side = torch.cat([torch.stack(goals), torch.stack(frames)], dim=-1)
            write_video(side_by_side, out / f"episode_{episode:02d}_{'success' if success else 'failure'}.mp4", fps=10)
    env.close()
    result = {
        "task": task_text,
        "success_rate": sum(successes) / n_episodes,
        "successes": successes,
        "episode_steps": lengths,
        "n_episodes": n_episodes,
        "seed": seed,
    }
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "eval.json").write_text(json.dumps(result, indent=2))
    logger.info("eval %r: %d/%d successes", task_text, sum(successes), n_episodes)
    return result


def _run_episode(env: EnvBase, policy: TensorDictModuleBase, max_steps: int) -> tuple[bool, int, list, list]:
    """One episode to its first success, its end or ``max_steps``: ``(success, steps, goal frames, frames)``."""
    td = env.reset()
    goals, frames, success = [td[keys.GOAL_PIXELS]], [td[keys.PIXELS]], False
    for step in range(max_steps):
        td = env.step(policy(td))
        nxt = td["next"]
        frames.append(nxt[keys.PIXELS])
        goals.append(nxt[keys.GOAL_PIXELS])
        if bool(nxt[keys.SUCCESS].any()):
            success = True
            break
        if bool(nxt[keys.DONE].any()):
            break
        td = step_mdp(td)
    return success, step + 1, goals, frames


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
