"""The video model interface: start frames and task texts in, imagined future frames out.

Anything that implements :meth:`VideoModel.generate` plugs into the rest of torchrl_vg (the subgoal
transform, the collector, evaluation): a trained diffusion model, an oracle, or your own.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence

import torch


class VideoModel(abc.ABC):
    """Imagines how a task unfolds from a start frame.

    Attributes:
        num_frames: frames returned by default (7 in the paper), spaced from the start frame (not
            included) to task completion (the last frame).
        condition_keys: extra tensordict entries the model needs besides the start frame (e.g. the
            oracle's ``"sim_state"``); :class:`~torchrl_vg.envs.transforms.VideoSubgoalTransform`
            passes them to :meth:`generate` as keyword arguments.

    Examples:
        >>> import torch
        >>> class Still(VideoModel):
        ...     '''Imagines nothing happens: every future frame is the start frame.'''
        ...     def generate(self, pixels, tasks, *, num_frames=None, generator=None):
        ...         self.check_inputs(pixels, tasks)
        ...         return pixels.unsqueeze(1).expand(-1, num_frames or self.num_frames, -1, -1, -1).clone()
        >>> frames = Still().generate(torch.zeros(2, 3, 8, 8, dtype=torch.uint8), ["open the door"] * 2)
        >>> frames.shape, frames.dtype
        (torch.Size([2, 7, 3, 8, 8]), torch.uint8)
    """

    num_frames: int = 7
    condition_keys: tuple[str, ...] = ()

    @abc.abstractmethod
    def generate(
        self,
        pixels: torch.Tensor,
        tasks: Sequence[str],
        *,
        num_frames: int | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Returns uint8 ``[B, T, 3, H, W]`` future frames for uint8 start frames ``[B, 3, H, W]``."""

    @staticmethod
    def check_inputs(pixels: torch.Tensor, tasks: Sequence[str]) -> None:
        """Raises a clear error for start frames or task lists that do not fit the interface."""
        if pixels.dtype != torch.uint8 or pixels.ndim != 4 or pixels.shape[1] != 3:
            raise ValueError(f"start frames must be uint8 [B, 3, H, W], got {pixels.dtype} {tuple(pixels.shape)}")
        if isinstance(tasks, str) or len(tasks) != pixels.shape[0]:
            raise ValueError(f"tasks must be a list of {pixels.shape[0]} strings (one per start frame), got {tasks!r}")


def video_module(video_model) -> torch.nn.Module | None:
    """The module that holds a video model's weights: the model itself when it is a module, or the module a wrapper
    keeps as ``.model`` (``ResizedVideoModel``, ``RetrievalEditVideoModel``, ``ConsensusVideoModel``; followed through
    wrappers of wrappers); ``None`` for a model without weights
    (the oracle, retrieval). What a learner hands its worker processes when the weights change (a refined model).

    Examples:
        >>> video_module(torch.nn.Linear(1, 1)) is not None, video_module(object())
        (True, None)
    """
    seen = 0
    while video_model is not None and seen < 8:  # wrappers of wrappers (a consensus of a resized model): the first module
        if isinstance(video_model, torch.nn.Module):
            return video_model
        video_model, seen = getattr(video_model, "model", None), seen + 1
    return None
