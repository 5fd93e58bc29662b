"""Expert episodes: the frames (and optionally actions) of one successful demonstration, their collection and file.

These are the containers every demo source fills (Meta-World's scripted expert in
:mod:`torchrl_vg.data.demos`, LIBERO's files, the navigation expert) and the video models read; they
import nothing else of torchrl_vg, so the envs and the video models can both use them.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from torchrl_vg import keys


@dataclass
class ExpertEpisode:
    """One successful expert episode.

    Attributes:
        frames: uint8 ``[T + 1, 3, H, W]``: the first observation to the success frame.
        task: the task name; ``task_text`` its description.
        actions: float32 ``[T, A]`` (``actions[t]`` leads from ``frames[t]`` to ``frames[t + 1]``),
            or ``None`` when actions were not kept.

    Examples:
        >>> import torch
        >>> ep = ExpertEpisode(torch.zeros(6, 3, 8, 8, dtype=torch.uint8), "door-open-v3", "open the door")
        >>> len(ep), ep.actions is None
        (6, True)
    """

    frames: torch.Tensor
    task: str
    task_text: str
    actions: torch.Tensor | None = None

    def __len__(self) -> int:
        return self.frames.shape[0]

    def as_steps(self, pad_end: int = 0) -> TensorDict:
        """The episode as collected steps ``[T + pad_end]`` (``pixels``, ``action``, ``("next", "pixels")``,
        ``("next", "done")``), ready for :meth:`~torchrl_vg.data.HindsightReplayBuffer.extend`; needs the actions.

        ``pad_end`` steps are appended that stay at the last frame and repeat the last action, as Diffusion Policy
        pads a demo's end: slices of ``horizon + 1`` frames (``pad_end = horizon - 1``) then also start in the last
        steps, so that the approach to the end is a training target; ``done`` is on the last step only.

        Examples:
            >>> import torch
            >>> ep = ExpertEpisode(torch.zeros(5, 3, 8, 8, dtype=torch.uint8), "t", "task", torch.arange(8.0).view(4, 2))
            >>> steps = ep.as_steps()
            >>> steps.shape, steps["next", "done"].flatten().tolist()
            (torch.Size([4]), [False, False, False, True])
            >>> padded = ep.as_steps(pad_end=2)
            >>> padded.shape, padded["action"][-3:, 0].tolist(), padded["next", "done"].flatten().tolist()
            (torch.Size([6]), [6.0, 6.0, 6.0], [False, False, False, False, False, True])
        """
        if self.actions is None:
            raise ValueError(f"this {self.task} episode has no actions: record it with keep_actions=True")
        if not (isinstance(pad_end, int) and pad_end >= 0):
            raise ValueError(f"pad_end={pad_end!r} must be an int >= 0")
        frames, actions = self.frames, self.actions
        if pad_end:
            frames = torch.cat([frames, frames[-1:].expand(pad_end, *frames.shape[1:])])
            actions = torch.cat([actions, actions[-1:].expand(pad_end, *actions.shape[1:])])
        t = actions.shape[0]
        done = torch.zeros(t, 1, dtype=torch.bool)
        done[-1] = True
        return TensorDict(
            {keys.PIXELS: frames[:-1], keys.ACTION: actions, "next": {keys.PIXELS: frames[1:], keys.DONE: done}}, [t]
        )


@dataclass
class ExpertDemos:
    """The episodes of :func:`~torchrl_vg.data.record_expert_episodes` and how many attempts failed.

    Examples:
        >>> import torch
        >>> ep = ExpertEpisode(torch.zeros(6, 3, 8, 8, dtype=torch.uint8), "door-open-v3", "open the door")
        >>> demos = ExpertDemos([ep, ep], n_failed=1)
        >>> len(demos), demos[0].task, [len(e) for e in demos]
        (2, 'door-open-v3', [6, 6])
    """

    episodes: list[ExpertEpisode] = field(default_factory=list)
    n_failed: int = 0

    def __len__(self) -> int:
        return len(self.episodes)

    def __iter__(self) -> Iterator[ExpertEpisode]:
        return iter(self.episodes)

    def __getitem__(self, index: int) -> ExpertEpisode:
        return self.episodes[index]


def save_expert_episode(episode: ExpertEpisode, path: str | Path) -> None:
    """Saves one episode as a compressed ``.npz`` (uint8 frames, optional float32 actions); its folder is made when missing.

    Examples:
        >>> import tempfile, torch
        >>> ep = ExpertEpisode(torch.zeros(3, 3, 8, 8, dtype=torch.uint8), "reach-v3", "reach the goal")
        >>> with tempfile.TemporaryDirectory() as d:
        ...     save_expert_episode(ep, f"{d}/ep.npz")
        ...     from torchrl_vg.data import load_expert_episodes
        ...     load_expert_episodes(d)[0].frames.shape
        torch.Size([3, 3, 8, 8])
    """
    arrays = {
        "frames": episode.frames.numpy(),
        "task": np.array(episode.task),
        "task_text": np.array(episode.task_text),
    }
    if episode.actions is not None:
        arrays["actions"] = episode.actions.numpy()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)


def episode_keyframes(episode: ExpertEpisode, num_frames: int, start: int = 0) -> torch.Tensor:
    """Frame ``start`` of ``episode`` and ``num_frames`` frames spaced uniformly from it to the last
    (the success frame): uint8 ``[num_frames + 1, 3, H, W]``, a start frame and its real plan.

    Examples:
        >>> import torch
        >>> ep = ExpertEpisode(torch.arange(9, dtype=torch.uint8).view(9, 1, 1, 1).expand(9, 3, 2, 2).contiguous(), "t", "task")
        >>> episode_keyframes(ep, 4)[:, 0, 0, 0].tolist()
        [0, 2, 4, 6, 8]
    """
    return episode.frames[torch.linspace(start, episode.frames.shape[0] - 1, num_frames + 1).round().long()]
