"""Action-free expert demonstrations from Meta-World's scripted policies.

The video model learns from the frames of these episodes only; the behaviour-cloning baselines also
ask for their actions (``keep_actions=True``). Episodes run with fresh object layouts, stop at the
first success, and only successful ones are kept. The episode containers and their file format live
in :mod:`torchrl_vg.expert_episode` (re-exported here); loading sits here because it resolves
Meta-World task names.
"""

from __future__ import annotations

import logging
import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tqdm.auto import tqdm

from torchrl_vg import keys
from torchrl_vg.envs.metaworld import make_metaworld_env, resolve_task
from torchrl_vg.expert_episode import ExpertDemos, ExpertEpisode, save_expert_episode

__all__ = [
    "ExpertDemos",
    "ExpertEpisode",
    "ScriptedExpertPolicy",
    "load_expert_episodes",
    "record_episodes",
    "record_expert_episodes",
    "save_expert_episode",
]

logger = logging.getLogger(__name__)


class ScriptedExpertPolicy(TensorDictModuleBase):
    """Meta-World's scripted V3 expert as a TorchRL policy.

    Reads the full 39-D state (``"observation"``, from ``make_metaworld_env(..., state="full")``)
    and writes ``"action"``. Leading batch dimensions are handled one state at a time.

    Args:
        task: a Meta-World v3 task name.

    Examples:
        >>> from torchrl_vg.envs import make_metaworld_env
        >>> env = make_metaworld_env("handle-press", image_size=32, state="full", seed=0)
        >>> td = env.rollout(3, ScriptedExpertPolicy("handle-press"))
        >>> td["action"].shape
        torch.Size([3, 4])
        >>> env.close()
    """

    def __init__(self, task: str) -> None:
        super().__init__()
        from metaworld.policies import ENV_POLICY_MAP

        self.task = resolve_task(task)
        self._expert = ENV_POLICY_MAP[self.task]()
        self.in_keys = [keys.OBSERVATION]
        self.out_keys = [keys.ACTION]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        state = tensordict.get(keys.OBSERVATION)
        if state.shape[-1] != 39:
            raise ValueError(
                f"the scripted expert needs Meta-World's full 39-D state, got {state.shape[-1]}-D: make "
                "the env with state='full'"
            )
        flat = state.reshape(-1, 39).detach().cpu().double().numpy()
        actions = np.stack([self._expert.get_action(s) for s in flat]).astype(np.float32)
        action = torch.from_numpy(actions).reshape(*state.shape[:-1], -1).to(state.device)
        tensordict.set(keys.ACTION, action)
        return tensordict


def record_expert_episodes(
    task: str,
    n_episodes: int,
    *,
    image_size: int | Sequence[int] = 128,
    camera: str = "corner",
    seed: int = 0,
    keep_actions: bool = False,
    out_dir: str | Path | None = None,
    max_episode_steps: int = 200,
    max_attempts: int | None = None,
    progress: bool = True,
) -> ExpertDemos:
    """Records ``n_episodes`` successful scripted-expert episodes of a Meta-World task.

    Each attempt starts from a fresh object layout (reproducible from ``seed``) and stops at the
    first success; failed attempts (no success within ``max_episode_steps``) are dropped, counted and
    logged, and more attempts are made, up to ``max_attempts`` (default ``2 * n_episodes + 10``).

    Args:
        task: a Meta-World v3 task name.
        n_episodes: how many successful episodes to return.

    Keyword Args:
        image_size, camera: as in :func:`~torchrl_vg.envs.make_metaworld_env`.
        seed: seeds the sequence of layouts.
        keep_actions: also keep the expert's actions (for behaviour-cloning baselines).
        out_dir: if given, each episode is also saved there as ``{task}_{i:04d}.npz`` (uint8 frames,
            compressed); :func:`load_expert_episodes` reads them back.
        max_episode_steps: the step limit of one attempt.
        max_attempts: stop after this many attempts even if fewer episodes succeeded.
        progress: show a tqdm bar.

    Examples:
        >>> demos = record_expert_episodes("handle-press", 1, image_size=32, progress=False)
        >>> len(demos), demos[0].frames.dtype, demos[0].task_text, demos[0].actions is None
        (1, torch.uint8, 'press the handle down', True)
    """
    if not (isinstance(n_episodes, int) and n_episodes >= 1):
        raise ValueError(f"n_episodes={n_episodes!r} must be a positive int")
    env = make_metaworld_env(
        task,
        image_size=image_size,
        camera=camera,
        max_episode_steps=max_episode_steps,
        seed=seed,
        state="full",
        terminate_on_success=True,
    )
    return record_episodes(env, ScriptedExpertPolicy(task), n_episodes, keep_actions=keep_actions, out_dir=out_dir,
                           max_episode_steps=max_episode_steps, max_attempts=max_attempts, progress=progress)


def record_episodes(
    env,
    policy: TensorDictModuleBase,
    n_episodes: int,
    *,
    keep_actions: bool = False,
    out_dir: str | Path | None = None,
    max_episode_steps: int = 200,
    max_attempts: int | None = None,
    progress: bool = True,
) -> ExpertDemos:
    """Records ``n_episodes`` successful episodes of ``policy`` in ``env`` (a torchrl_vg env that ends an episode at
    its first success, with ``task_name`` and ``task_text``; it is closed at the end): each attempt starts from the
    env's next reset, failed attempts are dropped, counted and logged, up to ``max_attempts`` (default
    ``2 * n_episodes + 10``); ``out_dir``: each episode also saved as ``{task}_{i:04d}.npz``. The loop of
    :func:`record_expert_episodes` and of other benchmarks' experts (the kitchen's: :func:`~torchrl_vg.data.record_kitchen_demos`).

    Examples:
        >>> from torchrl_vg.envs import make_metaworld_env
        >>> env = make_metaworld_env("handle-press", image_size=32, state="full", seed=0, terminate_on_success=True)
        >>> demos = record_episodes(env, ScriptedExpertPolicy("handle-press"), 1, keep_actions=True, progress=False)
        >>> len(demos), demos[0].actions.shape[-1]
        (1, 4)
    """
    if not (isinstance(n_episodes, int) and n_episodes >= 1):
        raise ValueError(f"n_episodes={n_episodes!r} must be a positive int")
    max_attempts = 2 * n_episodes + 10 if max_attempts is None else max_attempts
    out_path = Path(out_dir) if out_dir is not None else None
    if out_path is not None:
        out_path.mkdir(parents=True, exist_ok=True)
    demos = ExpertDemos()
    bar = tqdm(total=n_episodes, desc=f"expert {env.task_name}", disable=not progress)
    attempts = 0
    try:
        while len(demos) < n_episodes and attempts < max_attempts:
            attempts += 1
            td = env.rollout(max_episode_steps, policy, break_when_any_done=True)
            if not bool(td["next", keys.SUCCESS][-1].item()):
                demos.n_failed += 1
                bar.set_postfix(failed=demos.n_failed)
                continue
            frames = torch.cat([td[keys.PIXELS], td["next", keys.PIXELS][-1:]], dim=0).contiguous()
            episode = ExpertEpisode(
                frames=frames,
                task=env.task_name,
                task_text=env.task_text,
                actions=td[keys.ACTION].clone() if keep_actions else None,
            )
            if out_path is not None:
                save_expert_episode(episode, out_path / f"{env.task_name}_{len(demos):04d}.npz")
            demos.episodes.append(episode)
            bar.update(1)
    finally:
        bar.close()
        env.close()
    if demos.n_failed:
        logger.warning(
            "%s: %d of %d expert attempts failed and were dropped", env.task_name, demos.n_failed, attempts
        )
    if len(demos) < n_episodes:
        logger.warning(
            "%s: only %d of %d episodes succeeded within %d attempts",
            env.task_name, len(demos), n_episodes, max_attempts,
        )
    return demos


def load_expert_episodes(path: str | Path, *, task: str | None = None) -> ExpertDemos:
    """Loads the ``.npz`` episodes of a folder (optionally of one task), in file-name order.

    Raises:
        FileNotFoundError: the folder holds no episode files.
        ValueError: a file is not a valid episode (the message names it), ``task`` is not a
            Meta-World task, or none is of ``task`` (``door-open`` or ``door-open-v3``).

    Examples:
        >>> import tempfile, torch
        >>> ep = ExpertEpisode(torch.zeros(3, 3, 8, 8, dtype=torch.uint8), "door-open-v3", "open the door")
        >>> with tempfile.TemporaryDirectory() as d:
        ...     save_expert_episode(ep, f"{d}/000.npz")
        ...     demos = load_expert_episodes(d, task="door-open")
        >>> len(demos), demos[0].task_text
        (1, 'open the door')
    """
    folder = Path(path)
    files = sorted(folder.glob("*.npz"))
    if not files:
        raise FileNotFoundError(f"no expert episodes (*.npz) in {folder}; record them with record_expert_episodes")
    wanted = None if task is None else resolve_task(task)  # door-open names door-open-v3's files
    demos, seen = ExpertDemos(), set()
    for file in files:
        try:
            with np.load(file, allow_pickle=False) as data:
                frames = torch.from_numpy(data["frames"])
                name, text = str(data["task"]), str(data["task_text"])
                actions = torch.from_numpy(data["actions"]) if "actions" in data else None
        except (KeyError, ValueError, OSError, zipfile.BadZipFile) as err:
            raise ValueError(f"{file} is not a valid expert episode file ({err}); record it again") from err
        if frames.dtype != torch.uint8 or frames.ndim != 4 or frames.shape[1] != 3:
            raise ValueError(f"{file}: frames must be uint8 [T, 3, H, W], got {frames.dtype} {tuple(frames.shape)}")
        if wanted is None or name == wanted:
            demos.episodes.append(ExpertEpisode(frames, name, text, actions))
        seen.add(name)
    if not demos.episodes:  # a filter that matches nothing is a mistake, not an empty data set
        raise ValueError(f"no episodes of task={task!r} in {folder} (it has {sorted(seen)}); give one of those, e.g. door-open-v3")
    return demos
