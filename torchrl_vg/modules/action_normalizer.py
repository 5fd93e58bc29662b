"""Per-dim action bounds of a TorchRL spec, and the map between env units and [-1, 1]."""

from __future__ import annotations

import torch
from torch import nn
from torchrl.data import TensorSpec


def action_bounds(spec: TensorSpec) -> tuple[torch.Tensor, torch.Tensor]:
    """``(low, high)`` float tensors of one action (batch dims of the spec dropped).

    Examples:
        >>> from torchrl.data import Bounded
        >>> action_bounds(Bounded(-1.0, 2.0, shape=(3, 2)))
        (tensor([-1., -1.]), tensor([2., 2.]))
    """
    dim = spec.shape[-1]
    return spec.space.low.reshape(-1, dim)[0].float(), spec.space.high.reshape(-1, dim)[0].float()


class ActionNormalizer(nn.Module):
    """Maps actions between env units and [-1, 1] by per-dim bounds (buffers, so they move and save).

    Examples:
        >>> norm = ActionNormalizer(torch.tensor([0.0]), torch.tensor([2.0]))
        >>> norm.normalize(torch.tensor([1.5])), norm.denormalize(torch.tensor([3.0]))
        (tensor([0.5000]), tensor([2.]))
    """

    def __init__(self, low: torch.Tensor, high: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("action_low", low)
        self.register_buffer("action_high", high)

    def normalize(self, action: torch.Tensor) -> torch.Tensor:
        """Env units -> [-1, 1]."""
        return (action - self.action_low) / (self.action_high - self.action_low) * 2 - 1

    def denormalize(self, action: torch.Tensor) -> torch.Tensor:
        """[-1, 1] -> env units, clamped to the bounds (actions always lie in the spec)."""
        return (action.clamp(-1, 1) + 1) / 2 * (self.action_high - self.action_low) + self.action_low
