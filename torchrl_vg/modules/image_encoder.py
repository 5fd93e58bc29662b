"""Image encoders of the goal-conditioned policy: ResNet18 with GroupNorm and spatial-softmax keypoints.

The paper (and Diffusion Policy) use torchvision's ResNet18 trunk with every BatchNorm replaced by
GroupNorm (batch statistics mix observation and goal images across a batch and drift between
training and rollouts) and the global average pool replaced by a spatial softmax that turns each of
``num_keypoints`` feature maps into an expected (x, y) image position. The ``small`` trunk is built
from torchvision's ``BasicBlock`` with narrow channels, for CPU training.

Images come in as uint8 ``[B, 3, H, W]`` and are converted to float in [-1, 1] here, inside the model.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torchvision.models import resnet18
from torchvision.models.resnet import BasicBlock

ENCODERS = ("resnet18", "small")


def group_norm(channels: int) -> nn.GroupNorm:
    """GroupNorm with 16 channels per group (Diffusion Policy's BatchNorm replacement)."""
    return nn.GroupNorm(max(channels // 16, 1), channels)


class SpatialSoftmax(nn.Module):
    """Feature maps ``[B, C, H, W]`` -> ``num_keypoints`` expected (x, y) positions ``[B, 2K]`` in [-1, 1].

    Examples:
        >>> SpatialSoftmax(8, 4)(torch.randn(2, 8, 5, 6)).shape
        torch.Size([2, 8])
    """

    def __init__(self, in_channels: int, num_keypoints: int) -> None:
        super().__init__()
        self.keypoints = nn.Conv2d(in_channels, num_keypoints, kernel_size=1)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        maps = self.keypoints(features)
        b, k, h, w = maps.shape
        attention = maps.flatten(2).softmax(-1).view(b, k, h, w)
        ys = torch.linspace(-1, 1, h, device=maps.device, dtype=maps.dtype)
        xs = torch.linspace(-1, 1, w, device=maps.device, dtype=maps.dtype)
        x = (attention.sum(2) * xs).sum(-1)
        y = (attention.sum(3) * ys).sum(-1)
        return torch.stack([x, y], dim=-1).flatten(1)


def _small_trunk(channels: Sequence[int], in_channels: int) -> nn.Sequential:
    stem = nn.Sequential(nn.Conv2d(in_channels, channels[0], 3, stride=2, padding=1, bias=False), group_norm(channels[0]), nn.ReLU(inplace=True))
    layers = []
    for i, (cin, cout) in enumerate(zip(channels[:-1], channels[1:])):
        stride = 2 if i < len(channels) - 2 else 1
        down = nn.Sequential(nn.Conv2d(cin, cout, 1, stride=stride, bias=False), group_norm(cout))
        layers.append(BasicBlock(cin, cout, stride=stride, downsample=down, norm_layer=group_norm))
    return nn.Sequential(stem, *layers)


class ImageEncoder(nn.Module):
    """uint8 images ``[B, C, H, W]`` (C = ``in_channels``) -> features ``[B, feature_dim]``.

    Args:
        kind: ``"resnet18"`` (torchvision ResNet18 trunk, GroupNorm, random init) or ``"small"``.

    Keyword Args:
        num_keypoints: spatial-softmax keypoints (32 in the paper).
        feature_dim: output size (a linear map of the keypoints).
        small_channels: channels of the ``small`` trunk (stem, then one block per entry).
        in_channels: 3 for one image; 6 for an observation and a goal stacked channel-wise.

    Examples:
        >>> enc = ImageEncoder("small", feature_dim=16, small_channels=(8, 16, 32))
        >>> enc(torch.zeros(2, 3, 32, 32, dtype=torch.uint8)).shape
        torch.Size([2, 16])
    """

    def __init__(
        self,
        kind: str = "resnet18",
        *,
        num_keypoints: int = 32,
        feature_dim: int = 64,
        small_channels: Sequence[int] = (16, 32, 64, 128),
        in_channels: int = 3,
    ) -> None:
        super().__init__()
        if kind == "resnet18":
            net = resnet18(weights=None, norm_layer=group_norm)
            if in_channels != 3:
                net.conv1 = nn.Conv2d(in_channels, 64, kernel_size=7, stride=2, padding=3, bias=False)
            self.trunk = nn.Sequential(*list(net.children())[:-2])
            out_channels = 512
            #: the trunk's total stride: the smallest image it can encode.
            self.min_size = 32
        elif kind == "small":
            self.trunk = _small_trunk(small_channels, in_channels)
            out_channels = small_channels[-1]
            self.min_size = 2 ** (len(small_channels) - 1)
        else:
            raise ValueError(f"encoder kind={kind!r} is unknown; use one of {ENCODERS}")
        self.pool = SpatialSoftmax(out_channels, num_keypoints)
        self.project = nn.Linear(2 * num_keypoints, feature_dim)
        self.feature_dim, self.in_channels = feature_dim, in_channels

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        # channels-last: oneDNN's faster layout for these convolutions (the same values to ~1e-7, not bitwise): the small
        # preset's update x0.91 fp32 / x0.87 bf16 on one CPU thread (bench/against_commit.py ... bench/policy_speed.py)
        x = pixels.float().div(127.5).sub(1.0).contiguous(memory_format=torch.channels_last)
        return self.project(self.pool(self.trunk(x)))
