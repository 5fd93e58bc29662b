"""A video model that plans at a lower resolution than the env renders.

A diffusion video model's cost grows with its pixels: on a CPU, a ``small_p2`` model at 32x32 takes
about a quarter of the time per training step of one at 64x64, so the same hour trains it on about
four times the clips. :class:`ResizedVideoModel` lets such a model plan for a 64x64 env: the start
frame is averaged down to the model's size, and the plan is resized back up (bilinear). The plan
then carries no detail finer than the model's pixels, which a goal pathway of the same size
(``ChunkedDiffusionActor(goal_size=32)``) does not read anyway.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F

from torchrl_vg.image_size import as_image_size
from torchrl_vg.video_model import VideoModel


def resize_frames(frames: torch.Tensor, size: int | Sequence[int]) -> torch.Tensor:
    """uint8 frames ``[..., 3, H, W]`` resized to ``size``: area-averaged down, bilinear up (antialiased).

    Examples:
        >>> import torch
        >>> frames = torch.randint(0, 256, (2, 7, 3, 64, 64), dtype=torch.uint8)
        >>> resize_frames(frames, 32).shape, resize_frames(frames, 32).dtype
        (torch.Size([2, 7, 3, 32, 32]), torch.uint8)
    """
    if frames.dtype != torch.uint8 or frames.ndim < 3 or frames.shape[-3] != 3:
        raise ValueError(f"frames must be uint8 [..., 3, H, W], got {frames.dtype} {tuple(frames.shape)}")
    size = as_image_size(size)
    if tuple(frames.shape[-2:]) == size:
        return frames
    flat = frames.reshape(-1, *frames.shape[-3:]).float()
    down = size[0] <= frames.shape[-2] and size[1] <= frames.shape[-1]
    out = F.interpolate(flat, size=size, mode="area") if down else F.interpolate(flat, size=size, mode="bilinear", antialias=True, align_corners=False)
    return out.round().clamp(0, 255).to(torch.uint8).reshape(*frames.shape[:-2], *size)


class ResizedVideoModel(VideoModel):
    """Plans with ``model`` at its own image size and returns frames of ``image_size``.

    Args:
        model: any video model with an ``image_size`` (e.g. an ``AVDCVideoModel`` trained at 32x32).
        image_size: the env's image size, that of the start frames given and of the plans returned.

    Examples:
        >>> import torch
        >>> from torchrl_vg.video import AVDCVideoModel
        >>> small = AVDCVideoModel("tiny", image_size=8, num_frames=2, text_encoder=lambda t: torch.ones(len(t), 1, 384))
        >>> model = ResizedVideoModel(small, image_size=16)
        >>> model.generate(torch.zeros(1, 3, 16, 16, dtype=torch.uint8), ["open the door"]).shape
        torch.Size([1, 2, 3, 16, 16])
    """

    def __init__(self, model: VideoModel, image_size: int | Sequence[int]) -> None:
        if getattr(model, "image_size", None) is None:
            raise ValueError(f"{type(model).__name__} has no image_size: ResizedVideoModel wraps a model that plans at a fixed size")
        self.model, self.image_size = model, as_image_size(image_size)
        self.num_frames = model.num_frames
        self.condition_keys = model.condition_keys

    def generate(self, pixels: torch.Tensor, tasks: Sequence[str], *, num_frames: int | None = None,
                 generator: torch.Generator | None = None, **conditions) -> torch.Tensor:
        self.check_inputs(pixels, tasks)
        if tuple(pixels.shape[-2:]) != self.image_size:
            raise ValueError(f"start frames of size {tuple(pixels.shape[-2:])} do not match ResizedVideoModel's image_size={self.image_size}")
        plan = self.model.generate(resize_frames(pixels, self.model.image_size), tasks, num_frames=num_frames, generator=generator, **conditions)
        return resize_frames(plan, self.image_size)

    def __repr__(self) -> str:
        return f"ResizedVideoModel({type(self.model).__name__} at {self.model.image_size} -> {self.image_size})"
