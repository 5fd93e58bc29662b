"""The 1D convolutional UNet over an action chunk, conditioned by FiLM (Diffusion Policy's design).

Written here because no library we depend on provides it: diffusers' ``UNet1DModel`` has no
per-block FiLM conditioning on a global vector, and TorchRL's ``DiffusionActor`` is an MLP.

Shapes: the noisy chunk ``[B, h, A]`` is treated as a sequence of length ``h`` with ``A`` channels.
Each residual block sees the condition ``[diffusion-step embedding, observation and goal features]``
and turns it into a per-channel scale and bias (FiLM). With ``len(down_dims)`` levels the sequence is
halved ``len(down_dims) - 1`` times, so ``h`` must be divisible by ``2 ** (len(down_dims) - 1)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn


class SinusoidalStepEmbedding(nn.Module):
    """Sinusoidal embedding of the diffusion step ``[B] -> [B, dim]``.

    Examples:
        >>> SinusoidalStepEmbedding(8)(torch.tensor([0, 10])).shape
        torch.Size([2, 8])
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(torch.arange(half, device=t.device) * -(math.log(10000.0) / (half - 1)))
        args = t.float()[:, None] * freqs[None]
        return torch.cat([args.sin(), args.cos()], dim=-1)


class Conv1dBlock(nn.Sequential):
    """Conv1d -> GroupNorm -> Mish."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, n_groups: int) -> None:
        super().__init__(
            nn.Conv1d(in_channels, out_channels, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, out_channels),
            nn.Mish(),
        )


class ConditionalResidualBlock1D(nn.Module):
    """Two conv blocks with a FiLM (scale, bias) from the condition in between, plus a residual."""

    def __init__(self, in_channels: int, out_channels: int, cond_dim: int, kernel_size: int, n_groups: int) -> None:
        super().__init__()
        self.blocks = nn.ModuleList(
            [Conv1dBlock(in_channels, out_channels, kernel_size, n_groups), Conv1dBlock(out_channels, out_channels, kernel_size, n_groups)]
        )
        self.out_channels = out_channels
        self.cond_encoder = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * out_channels))
        self.residual_conv = nn.Conv1d(in_channels, out_channels, 1) if in_channels != out_channels else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        out = self.blocks[0](x)
        scale, bias = self.cond_encoder(cond).unsqueeze(-1).chunk(2, dim=1)
        out = self.blocks[1](scale * out + bias)
        return out + self.residual_conv(x)


class ConditionalUnet1D(nn.Module):
    """Predicts the noise of a noisy action chunk given the diffusion step and a global condition.

    Args:
        action_dim: ``A``, channels of the chunk.
        cond_dim: size of the global condition (observation and goal features).

    Keyword Args:
        down_dims: channels per level (the release: 256, 512, 1024).
        kernel_size: convolution kernel (5 in the release).
        step_embed_dim: size of the diffusion-step embedding (128 in Diffusion Policy's image configs).
        n_groups: GroupNorm groups.

    Examples:
        >>> net = ConditionalUnet1D(4, 16, down_dims=(32, 64), n_groups=4)
        >>> net(torch.randn(2, 16, 4), torch.tensor([3, 50]), torch.randn(2, 16)).shape
        torch.Size([2, 16, 4])
    """

    def __init__(
        self,
        action_dim: int,
        cond_dim: int,
        *,
        down_dims: Sequence[int] = (256, 512, 1024),
        kernel_size: int = 5,
        step_embed_dim: int = 128,
        n_groups: int = 8,
    ) -> None:
        super().__init__()
        bad = [d for d in down_dims if d % n_groups]
        if bad:
            raise ValueError(f"down_dims={tuple(down_dims)} must be multiples of n_groups={n_groups}")
        self.downsampling = 2 ** (len(down_dims) - 1)
        self.step_encoder = nn.Sequential(
            SinusoidalStepEmbedding(step_embed_dim),
            nn.Linear(step_embed_dim, 4 * step_embed_dim),
            nn.Mish(),
            nn.Linear(4 * step_embed_dim, step_embed_dim),
        )
        full_cond = step_embed_dim + cond_dim
        dims = [action_dim, *down_dims]
        pairs = list(zip(dims[:-1], dims[1:]))

        def block(i, o):
            return ConditionalResidualBlock1D(i, o, full_cond, kernel_size, n_groups)

        self.down = nn.ModuleList()
        for level, (i, o) in enumerate(pairs):
            last = level == len(pairs) - 1
            self.down.append(nn.ModuleList([block(i, o), block(o, o), nn.Identity() if last else nn.Conv1d(o, o, 3, 2, 1)]))
        self.mid = nn.ModuleList([block(down_dims[-1], down_dims[-1]), block(down_dims[-1], down_dims[-1])])
        # Every up level upsamples (as many as the down levels that downsample); as in Diffusion
        # Policy, the first level's full-length skip is not used.
        self.up = nn.ModuleList()
        for i, o in reversed(pairs[1:]):
            self.up.append(nn.ModuleList([block(2 * o, i), block(i, i), nn.ConvTranspose1d(i, i, 4, 2, 1)]))
        self.final = nn.Sequential(Conv1dBlock(down_dims[0], down_dims[0], kernel_size, n_groups), nn.Conv1d(down_dims[0], action_dim, 1))

    def forward(self, sample: torch.Tensor, timestep: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """``sample`` ``[B, h, A]``, ``timestep`` ``[B]`` (or a scalar), ``cond`` ``[B, cond_dim]``."""
        x = sample.transpose(1, 2)
        t = timestep.expand(sample.shape[0]) if timestep.ndim == 0 else timestep
        c = torch.cat([self.step_encoder(t), cond], dim=-1)
        skips = []
        for res1, res2, down in self.down:
            x = res2(res1(x, c), c)
            skips.append(x)
            x = down(x)
        for res in self.mid:
            x = res(x, c)
        for res1, res2, up in self.up:
            x = torch.cat([x, skips.pop()], dim=1)
            x = up(res2(res1(x, c), c))
        return self.final(x).transpose(1, 2)
