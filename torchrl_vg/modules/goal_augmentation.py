"""Goal-frame corruptions in training, so that the policy also reaches *generated* goal frames.

The goal encoder only ever sees real frames in training (hindsight goals: the frame ``h`` steps
later) and a video model's frames at test time, which are grainy (few DDIM steps from a small
network) or blurred (an average of the demos' paths). :class:`GoalAugmentation` corrupts a random
share of the training goals the way such plans differ from real frames:

- ``shift``: a random translation of up to ``shift`` pixels, edges replicated (DrQ's augmentation);
  a plan's arm and door sit a few pixels off the real ones;
- ``blur``: a Gaussian blur of random width (``sigma`` up to ``blur_sigma`` pixels);
- ``noise``: additive Gaussian pixel noise of random strength (up to ``noise_std`` of the [0, 1]
  range), the grain of a few-step sample.

It works on uint8 images on the model's device, batch-wise, and returns uint8 (the encoders' input
contract), so the replay keeps its uint8 frames untouched. The default strengths are those of the
CPU video model's error: plan MSE 0.013 in [-1, 1] is an RMS error of ~0.06 of the [0, 1] range.

Written here rather than taken from ``torchvision.transforms.v2``: those draw one shift / one
blur width per call, and every sample of the batch needs its own.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

#: the corruptions :class:`GoalAugmentation` knows, in the order it applies them
KINDS = ("shift", "blur", "noise")


def parse_goal_augment(spec: str | Sequence[str] | None) -> tuple[str, ...]:
    """The corruptions named by ``spec``: ``"none"`` / ``None`` / ``""``, or kinds joined by ``+``.

    Examples:
        >>> parse_goal_augment("shift+blur+noise"), parse_goal_augment("none")
        (('shift', 'blur', 'noise'), ())
    """
    if spec is None:
        return ()
    names = spec.split("+") if isinstance(spec, str) else list(spec)
    names = [n.strip() for n in names if n.strip() and n.strip() != "none"]
    bad = [n for n in names if n not in KINDS]
    if bad:
        raise ValueError(f"goal_augment={spec!r} has unknown kinds {bad}: use none or any of {'+'.join(KINDS)} joined by '+'")
    return tuple(dict.fromkeys(names))


class GoalAugmentation(nn.Module):
    """Corrupts a random share ``p`` of a batch of uint8 goal frames (training only).

    Args:
        kinds: corruptions to apply, any of ``"shift"``, ``"blur"``, ``"noise"`` (or a ``+``-joined
            string, e.g. ``"shift+blur+noise"``). Each chosen sample gets all of them, each at a
            random strength drawn uniformly up to its maximum.

    Keyword Args:
        p: the share of samples corrupted; the others keep the real frame.
        shift: the largest translation in pixels (DrQ: 4 at 84 px).
        blur_sigma: the largest Gaussian blur width in pixels.
        noise_std: the largest pixel-noise standard deviation, as a share of the [0, 1] range.
        generator: the random stream (``None``: torch's global one, on the images' device).

    Examples:
        >>> import torch
        >>> aug = GoalAugmentation("shift+blur+noise", p=1.0, generator=torch.Generator().manual_seed(0))
        >>> goal = torch.randint(0, 256, (4, 3, 32, 32), dtype=torch.uint8)
        >>> out = aug(goal)
        >>> out.dtype, out.shape, bool((out != goal).any())
        (torch.uint8, torch.Size([4, 3, 32, 32]), True)
        >>> bool((GoalAugmentation("none")(goal) == goal).all())
        True
    """

    def __init__(
        self,
        kinds: str | Sequence[str] = KINDS,
        *,
        p: float = 0.5,
        shift: int = 4,
        blur_sigma: float = 1.5,
        noise_std: float = 0.06,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        self.kinds = parse_goal_augment(kinds)
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"goal augmentation p={p!r} must be in [0, 1] (the share of goals corrupted)")
        for name, value in (("shift", shift), ("blur_sigma", blur_sigma), ("noise_std", noise_std)):
            if value < 0:
                raise ValueError(f"goal augmentation {name}={value!r} must be >= 0")
        self.p, self.shift, self.blur_sigma, self.noise_std = p, int(shift), float(blur_sigma), float(noise_std)
        self.generator = generator

    def _rand(self, *shape: int, device: torch.device) -> torch.Tensor:
        # drawn on the CPU when a CPU generator is given (a CUDA batch then gets the same draws), else on the device
        g = self.generator
        return torch.rand(*shape, generator=g, device=g.device if g is not None else device).to(device)

    def forward(self, goal: torch.Tensor) -> torch.Tensor:
        if not self.kinds or self.p == 0.0:
            return goal
        if goal.dtype != torch.uint8 or goal.ndim != 4:
            raise ValueError(f"goal augmentation takes uint8 [B, 3, H, W] goal frames, got {goal.dtype} {tuple(goal.shape)}")
        b, device = goal.shape[0], goal.device
        chosen = self._rand(b, device=device) < self.p
        if not bool(chosen.any()):
            return goal
        x = goal[chosen].float()
        n = x.shape[0]
        if "shift" in self.kinds and self.shift > 0:
            x = self._shift(x, (self._rand(n, 2, device=device) * (2 * self.shift + 1)).floor() - self.shift)
        if "blur" in self.kinds and self.blur_sigma > 0:
            x = self._blur(x, self._rand(n, device=device) * self.blur_sigma)
        if "noise" in self.kinds and self.noise_std > 0:
            std = 255.0 * self.noise_std * self._rand(n, 1, 1, 1, device=device)
            g = self.generator
            x = x + std * torch.randn(x.shape, generator=g, device=g.device if g is not None else device).to(device)
        out = goal.clone()
        out[chosen] = x.round().clamp(0, 255).to(torch.uint8)
        return out

    @staticmethod
    def _shift(x: torch.Tensor, offset: torch.Tensor) -> torch.Tensor:
        """Integer translations ``offset`` ``[N, 2]`` (dy, dx) of ``x`` ``[N, C, H, W]``, edges replicated."""
        n, _, h, w = x.shape
        pad = int(offset.abs().max())
        if pad == 0:
            return x
        padded = F.pad(x, (pad,) * 4, mode="replicate")
        rows = (torch.arange(h, device=x.device) + pad).view(1, h, 1) + offset[:, 0].long().view(n, 1, 1)
        cols = (torch.arange(w, device=x.device) + pad).view(1, 1, w) + offset[:, 1].long().view(n, 1, 1)
        index = (rows * padded.shape[-1] + cols).view(n, 1, h * w).expand(-1, x.shape[1], -1)
        return padded.flatten(2).gather(2, index).view_as(x)

    @staticmethod
    def _blur(x: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
        """A separable Gaussian blur of each sample with its own ``sigma`` ``[N]`` (0: unchanged)."""
        n, c, h, w = x.shape
        radius = max(1, int(torch.ceil(3 * sigma.max()).item()))
        t = torch.arange(-radius, radius + 1, device=x.device, dtype=x.dtype)
        kernel = torch.exp(-0.5 * (t.view(1, -1) / sigma.clamp_min(1e-3).view(-1, 1)) ** 2)
        kernel = kernel / kernel.sum(dim=1, keepdim=True)  # [N, k]; sigma ~ 0 gives a delta
        weight = kernel.repeat_interleave(c, dim=0)  # one kernel per (sample, channel): a grouped conv
        y = F.pad(x.reshape(1, n * c, h, w), (radius, radius, radius, radius), mode="replicate")
        y = F.conv2d(y, weight.view(n * c, 1, 1, -1), groups=n * c)
        y = F.conv2d(y, weight.view(n * c, 1, -1, 1), groups=n * c)
        return y.view(n, c, h, w)

    def extra_repr(self) -> str:
        return f"kinds={'+'.join(self.kinds) or 'none'}, p={self.p}, shift={self.shift}, blur_sigma={self.blur_sigma}, noise_std={self.noise_std}"
