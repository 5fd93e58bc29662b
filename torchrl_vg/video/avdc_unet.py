"""AVDC's video denoiser (its ``UnetMW``): a guided-diffusion 3D UNet over (frames, height, width).

Re-implemented from the published architecture with the same module names, so that the state dict
of AVDC's released Meta-World checkpoint loads as is (``tests/video/avdc_unetmw_keys.txt`` lists
every name and shape). Nothing here exists in diffusers or torchvision: diffusers' 3D UNets use
other blocks (and names), and AVDC's convolutions are factorised (a 2D spatial conv per frame, then
a 1D temporal conv per pixel).

Layout: the network sees ``[B, 6, F, H, W]``: the F noisy frames and the start frame repeated F
times, stacked on channels (noisy first). The text conditions the network through a Perceiver
resampler whose mean latent is added to the diffusion-step embedding.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class AVDCUnetConfig:
    """Sizes of the 3D UNet. The defaults are AVDC's Meta-World ``UnetMW`` (201,087,649 parameters).

    Examples:
        >>> import dataclasses
        >>> cfg = dataclasses.replace(AVDCUnetConfig(), model_channels=32, patch_size=2)
        >>> cfg.model_channels, cfg.channel_mult, cfg.text_dim
        (32, (1, 2, 3, 4, 5), 512)
    """

    model_channels: int = 128
    channel_mult: tuple[int, ...] = (1, 2, 3, 4, 5)
    num_res_blocks: int = 2
    attention_resolutions: tuple[int, ...] = (8, 16)  # downsampling factors with attention
    num_head_channels: int = 32
    text_dim: int = 512  # CLIP ViT-B/32 token width
    perceiver_depth: int = 2
    perceiver_latents: int = 64
    perceiver_mean_latents: int = 4
    perceiver_heads: int = 8
    perceiver_dim_head: int = 64
    max_text_len: int = 512
    dropout: float = 0.0
    # not AVDC's (1 keeps its parameters): fold each p x p pixel patch into channels before the first
    # convolution and unfold after the last, so that the UNet runs at H / p x W / p. For the same
    # compute it affords p times wider layers: on a CPU the full-resolution convolutions of a narrow
    # UNet cost most of a step and learn least.
    patch_size: int = 1
    # not AVDC's (False keeps its parameters): the network also sees a reference plan, 3 more input
    # channels per frame (e.g. the nearest demo's frames; AVDCVideoModel then diffuses the plan's
    # differences from it), and its last convolution starts at zero: an untrained network
    # predicts no difference, so that (with prediction_type="sample") its plans start as the
    # reference and training corrects them
    reference_plan: bool = False


class GainLayerNorm(nn.Module):
    """LayerNorm with a gain and no bias (the Perceiver's)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.g = nn.Parameter(torch.ones(dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        eps = 1e-5 if x.dtype == torch.float32 else 1e-3
        var, mean = torch.var_mean(x, dim=-1, unbiased=False, keepdim=True)
        return (x - mean) * (var + eps).rsqrt() * self.g


class GroupNorm32(nn.GroupNorm):
    """GroupNorm computed in float32."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(x.float()).type(x.dtype)


def norm(channels: int) -> GroupNorm32:
    return GroupNorm32(32 if channels % 32 == 0 else math.gcd(32, channels), channels)


class Conv3d(nn.Module):
    """A per-frame 2D convolution followed, for kernels > 1, by a per-pixel temporal convolution
    over the frames (kernel 3, zero-padded, initialised to the identity)."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, *, stride: int = 1) -> None:
        super().__init__()
        self.spatial_conv = nn.Conv2d(in_channels, out_channels, kernel_size, stride=stride, padding=kernel_size // 2)
        self.temporal_conv = None
        if kernel_size > 1:
            self.temporal_conv = nn.Conv1d(out_channels, out_channels, 3)
            nn.init.dirac_(self.temporal_conv.weight)
            nn.init.zeros_(self.temporal_conv.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # The weights live in Conv2d/Conv1d modules (AVDC's parameter names and shapes); the forward
        # applies them to [B, C, F, H, W] directly, the spatial one as a (1, k, k) conv3d and the
        # temporal one as a (3, 1) conv2d over [B, C, F, H*W]: no frame/pixel transposes, which cost
        # 20-35 % of a small-preset CPU train step (bench/video_speed.py --train measures both).
        s, k = self.spatial_conv.stride[0], self.spatial_conv.kernel_size[0]
        x = F.conv3d(x, self.spatial_conv.weight.unsqueeze(2), self.spatial_conv.bias, stride=(1, s, s), padding=(0, k // 2, k // 2))
        if self.temporal_conv is None:
            return x
        b, c, f, h, w = x.shape
        t = F.conv2d(x.reshape(b, c, f, h * w), self.temporal_conv.weight.unsqueeze(-1), self.temporal_conv.bias, padding=(1, 0))
        return t.reshape(b, c, f, h, w)


def zero_init(module: nn.Module) -> nn.Module:
    for p in module.parameters():
        nn.init.zeros_(p)
    return module


class ResBlock(nn.Module):
    """GroupNorm-SiLU-conv, plus the step embedding, then GroupNorm-SiLU-dropout-conv, plus a skip."""

    def __init__(self, in_channels: int, out_channels: int, emb_dim: int, dropout: float) -> None:
        super().__init__()
        self.in_layers = nn.Sequential(norm(in_channels), nn.SiLU(), Conv3d(in_channels, out_channels, 3))
        self.emb_layers = nn.Sequential(nn.SiLU(), nn.Linear(emb_dim, out_channels))
        self.out_layers = nn.Sequential(norm(out_channels), nn.SiLU(), nn.Dropout(dropout), zero_init(Conv3d(out_channels, out_channels, 3)))
        self.skip_connection = nn.Identity() if in_channels == out_channels else Conv3d(in_channels, out_channels, 1)

    def forward(self, x: torch.Tensor, emb: torch.Tensor) -> torch.Tensor:
        h = self.in_layers(x) + self.emb_layers(emb)[:, :, None, None, None]
        return self.skip_connection(x) + self.out_layers(h)


class AttentionBlock(nn.Module):
    """Spatial self-attention within each frame (heads of ``head_channels``; legacy q/k/v split)."""

    def __init__(self, channels: int, head_channels: int) -> None:
        super().__init__()
        self.heads = channels // head_channels
        self.norm = norm(channels)
        self.qkv = nn.Conv1d(channels, 3 * channels, 1)
        self.proj_out = nn.Conv1d(channels, channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, f, h, w = x.shape
        seq = x.transpose(1, 2).reshape(b * f, c, h * w)
        qkv = self.qkv(self.norm(seq))
        n = seq.shape[0]
        head = c // self.heads
        q, k, v = qkv.reshape(n * self.heads, 3 * head, h * w).split(head, dim=1)
        scale = 1 / math.sqrt(math.sqrt(head))
        weight = torch.einsum("bct,bcs->bts", q * scale, k * scale).softmax(dim=-1)
        out = torch.einsum("bts,bcs->bct", weight, v).reshape(n, c, h * w)
        out = (seq + self.proj_out(out)).reshape(b, f, c, h, w)
        return out.transpose(1, 2)


class Downsample(nn.Module):
    def __init__(self, channels: int) -> None:
        super().__init__()
        self.op = Conv3d(channels, channels, 3, stride=2)  # halves H and W, keeps the frames

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.op(x)


class Upsample(nn.Module):
    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv = Conv3d(channels, channels, 3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(F.interpolate(x, scale_factor=(1, 2, 2), mode="nearest"))


class EmbedSequential(nn.Sequential):
    """A sequence of blocks; those that take the step embedding get it."""

    def forward(self, x: torch.Tensor, emb: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        for layer in self:
            x = layer(x, emb) if isinstance(layer, ResBlock) else layer(x)
        return x


class PerceiverAttention(nn.Module):
    def __init__(self, dim: int, heads: int, dim_head: int, scale: float = 8.0) -> None:
        super().__init__()
        inner = heads * dim_head
        self.heads, self.scale = heads, scale
        self.norm = nn.LayerNorm(dim)
        self.norm_latents = nn.LayerNorm(dim)
        self.to_q = nn.Linear(dim, inner, bias=False)
        self.to_kv = nn.Linear(dim, 2 * inner, bias=False)
        self.q_scale = nn.Parameter(torch.ones(dim_head))
        self.k_scale = nn.Parameter(torch.ones(dim_head))
        self.to_out = nn.Sequential(nn.Linear(inner, dim, bias=False), nn.LayerNorm(dim))

    def _heads(self, t: torch.Tensor) -> torch.Tensor:
        b, n, _ = t.shape
        return t.reshape(b, n, self.heads, -1).transpose(1, 2)

    def forward(self, x: torch.Tensor, latents: torch.Tensor) -> torch.Tensor:
        x, latents = self.norm(x), self.norm_latents(latents)
        q = self._heads(self.to_q(latents))
        k, v = (self._heads(t) for t in self.to_kv(torch.cat([x, latents], dim=-2)).chunk(2, dim=-1))
        q = F.normalize(q, dim=-1) * self.q_scale
        k = F.normalize(k, dim=-1) * self.k_scale
        attn = (q @ k.transpose(-1, -2) * self.scale).softmax(dim=-1)
        out = (attn @ v).transpose(1, 2).flatten(2)
        return self.to_out(out)


class PerceiverResampler(nn.Module):
    """Text tokens ``[B, L, D]`` -> a fixed set of latents ``[B, n_mean + n_latents, D]``."""

    def __init__(self, dim: int, *, depth: int, num_latents: int, num_mean_latents: int, heads: int, dim_head: int, max_len: int) -> None:
        super().__init__()
        self.pos_emb = nn.Embedding(max_len, dim)
        self.latents = nn.Parameter(torch.randn(num_latents, dim))
        self.num_mean_latents = num_mean_latents
        self.to_latents_from_mean_pooled_seq = nn.Sequential(GainLayerNorm(dim), nn.Linear(dim, dim * num_mean_latents))
        self.layers = nn.ModuleList(
            nn.ModuleList(
                [
                    PerceiverAttention(dim, heads, dim_head),
                    nn.Sequential(GainLayerNorm(dim), nn.Linear(dim, 4 * dim, bias=False), nn.GELU(), GainLayerNorm(4 * dim), nn.Linear(4 * dim, dim, bias=False)),
                ]
            )
            for _ in range(depth)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        with_pos = x + self.pos_emb(torch.arange(n, device=x.device))
        mean_latents = self.to_latents_from_mean_pooled_seq(x.mean(dim=1)).reshape(b, self.num_mean_latents, d)
        latents = torch.cat([mean_latents, self.latents.expand(b, -1, -1)], dim=1)
        for attn, ff in self.layers:
            latents = attn(with_pos, latents) + latents
            latents = ff(latents) + latents
        return latents


def timestep_embedding(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """Sinusoidal embedding, [cos, sin] order (guided-diffusion's)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    args = t.float()[:, None] * freqs[None]
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1)


class _UNetModel(nn.Module):
    def __init__(self, cfg: AVDCUnetConfig, in_channels: int = 6, out_channels: int = 3) -> None:
        super().__init__()
        mc, emb_dim = cfg.model_channels, 4 * cfg.model_channels
        self.model_channels = mc
        self.time_embed = nn.Sequential(nn.Linear(mc, emb_dim), nn.SiLU(), nn.Linear(emb_dim, emb_dim))
        self.task_attnpool = nn.Sequential(
            PerceiverResampler(
                cfg.text_dim,
                depth=cfg.perceiver_depth,
                num_latents=cfg.perceiver_latents,
                num_mean_latents=cfg.perceiver_mean_latents,
                heads=cfg.perceiver_heads,
                dim_head=cfg.perceiver_dim_head,
                max_len=cfg.max_text_len,
            ),
            nn.Linear(cfg.text_dim, emb_dim),
        )
        self.input_blocks = nn.ModuleList([EmbedSequential(Conv3d(in_channels, mc, 3))])
        chans, ch, ds = [mc], mc, 1
        for level, mult in enumerate(cfg.channel_mult):
            for _ in range(cfg.num_res_blocks):
                layers: list[nn.Module] = [ResBlock(ch, mult * mc, emb_dim, cfg.dropout)]
                ch = mult * mc
                if ds in cfg.attention_resolutions:
                    layers.append(AttentionBlock(ch, cfg.num_head_channels))
                self.input_blocks.append(EmbedSequential(*layers))
                chans.append(ch)
            if level != len(cfg.channel_mult) - 1:
                self.input_blocks.append(EmbedSequential(Downsample(ch)))
                chans.append(ch)
                ds *= 2
        self.middle_block = EmbedSequential(
            ResBlock(ch, ch, emb_dim, cfg.dropout), AttentionBlock(ch, cfg.num_head_channels), ResBlock(ch, ch, emb_dim, cfg.dropout)
        )
        self.output_blocks = nn.ModuleList()
        for level, mult in list(enumerate(cfg.channel_mult))[::-1]:
            for i in range(cfg.num_res_blocks + 1):
                layers = [ResBlock(ch + chans.pop(), mult * mc, emb_dim, cfg.dropout)]
                ch = mult * mc
                if ds in cfg.attention_resolutions:
                    layers.append(AttentionBlock(ch, cfg.num_head_channels))
                if level and i == cfg.num_res_blocks:
                    layers.append(Upsample(ch))
                    ds //= 2
                self.output_blocks.append(EmbedSequential(*layers))
        self.out = nn.Sequential(norm(ch), nn.SiLU(), Conv3d(mc, out_channels, 3))

    def forward(self, x: torch.Tensor, t: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        emb = self.time_embed(timestep_embedding(t, self.model_channels))
        emb = emb + self.task_attnpool(text).mean(dim=1)
        skips, h = [], x
        for block in self.input_blocks:
            h = block(h, emb)
            skips.append(h)
        h = self.middle_block(h, emb)
        for block in self.output_blocks:
            h = block(torch.cat([h, skips.pop()], dim=1), emb)
        return self.out(h)


class AVDCUnet(nn.Module):
    """The denoiser: noisy future frames, the start frame, the step and the text -> a prediction.

    Args:
        config: the sizes (default: AVDC's Meta-World ``UnetMW``).

    Shapes: ``x`` is ``[B, 3 * F + 3, H, W]`` (F noisy frames flattened frame-major, then the start
    frame, as AVDC feeds it); returns ``[B, 3 * F, H, W]``. ``text`` is ``[B, L, text_dim]``.
    ``reference`` (only and always with ``config.reference_plan``) is ``[B, 3 * F, H, W]``.

    Examples:
        >>> cfg = AVDCUnetConfig(model_channels=32, channel_mult=(1, 2), num_res_blocks=1, attention_resolutions=(2,),
        ...                      text_dim=16, perceiver_depth=1, perceiver_latents=4, perceiver_heads=2, perceiver_dim_head=8)
        >>> net = AVDCUnet(cfg)
        >>> net(torch.randn(2, 3 * 3 + 3, 16, 16), torch.tensor([0, 5]), torch.randn(2, 1, 16)).shape
        torch.Size([2, 9, 16, 16])
    """

    def __init__(self, config: AVDCUnetConfig | None = None) -> None:
        super().__init__()
        self.config = config or AVDCUnetConfig()
        p = self.config.patch_size
        if not (isinstance(p, int) and p >= 1):
            raise ValueError(f"patch_size={p!r} must be a positive int (1: AVDC's)")
        self.unet = _UNetModel(self.config, in_channels=(9 if self.config.reference_plan else 6) * p * p, out_channels=3 * p * p)
        if self.config.reference_plan:
            zero_init(self.unet.out[-1].spatial_conv)  # the temporal conv after it stays the identity: gradients flow
        self.downsampling = p * 2 ** (len(self.config.channel_mult) - 1)

    def forward(self, x: torch.Tensor, t: torch.Tensor, text: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        if self.config.reference_plan != (reference is not None):
            raise ValueError(
                "this network takes a reference plan: pass reference=" if self.config.reference_plan
                else "reference= needs a network built with reference_plan=True"
            )
        b, c, h, w = x.shape
        frames = c // 3 - 1
        p = self.config.patch_size

        def per_frame(v: torch.Tensor) -> torch.Tensor:  # [B, 3 * F, H, W] -> [B, 3 * p * p, F, H / p, W / p]
            return F.pixel_unshuffle(v, p).reshape(b, frames, 3 * p * p, h // p, w // p).transpose(1, 2)

        start = F.pixel_unshuffle(x[:, 3 * frames :], p).unsqueeze(2).expand(-1, -1, frames, -1, -1)
        parts = [per_frame(x[:, : 3 * frames]), start] + ([] if reference is None else [per_frame(reference)])
        out = self.unet(torch.cat(parts, dim=1), t, text)
        return F.pixel_shuffle(out.transpose(1, 2).reshape(b, frames * 3 * p * p, h // p, w // p), p)


def unetmw_keys_and_shapes(module: nn.Module) -> Sequence[tuple[str, tuple[int, ...]]]:
    """``(name, shape)`` of every state-dict entry, in order (for comparing with AVDC's)."""
    return [(k, tuple(v.shape)) for k, v in module.state_dict().items()]
