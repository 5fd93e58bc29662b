"""An exponential moving average of a policy's weights, for evaluation and rollouts.

The averaging is diffusers' ``EMAModel`` with Diffusion Policy's schedule: decay
``1 - (1 + step / inv_gamma) ** -power`` (power 0.75), capped at ``max_decay`` (0.9999). This module
keeps a frozen copy of the policy whose weights are the averages, ready to act in envs.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping

from torch import nn


class PolicyEMA:
    """A frozen copy of ``policy`` holding the moving average of its weights.

    Args:
        policy: the module being trained.

    Keyword Args:
        power: warm-up power of the decay schedule (0.75 in Diffusion Policy).
        max_decay: the decay's upper bound (0.9999).
        inv_gamma: warm-up speed (1.0).
        update_after_step: steps before averaging starts (0).

    Examples:
        >>> import torch
        >>> net = torch.nn.Linear(2, 2)
        >>> ema = PolicyEMA(net)
        >>> ema.step()  # the first step's decay is 0: the average starts at the weights
        >>> with torch.no_grad():
        ...     _ = net.weight.add_(1.0)
        >>> ema.step()
        >>> round(ema.decay, 3), bool((ema.module.weight != net.weight).all())
        (0.405, True)
    """

    def __init__(
        self,
        policy: nn.Module,
        *,
        power: float = 0.75,
        max_decay: float = 0.9999,
        inv_gamma: float = 1.0,
        update_after_step: int = 0,
    ) -> None:
        # imported here, not at the top: diffusers.training_utils pulls in DiffusionPipeline and every diffusers model
        # (~30 % of `import torchrl_vg`'s time), which the env, evaluation and Ray worker processes never need
        from diffusers.training_utils import EMAModel

        self.policy = policy
        self._module = copy.deepcopy(policy).requires_grad_(False).eval()
        self._ema = EMAModel(
            policy.parameters(),
            decay=max_decay,
            min_decay=0.0,
            update_after_step=update_after_step,
            use_ema_warmup=True,
            inv_gamma=inv_gamma,
            power=power,
        )
        self._stale = False

    def step(self) -> None:
        """Folds the policy's current weights into the average (call after each optimiser step)."""
        self._ema.step(self.policy.parameters())
        self._stale = True

    @property
    def decay(self) -> float:
        """The decay used at the last step."""
        return self._ema.cur_decay_value if self._ema.cur_decay_value is not None else 0.0

    @property
    def module(self) -> nn.Module:
        """The averaged policy (weights copied in lazily, when they changed)."""
        if self._stale:
            self._ema.copy_to(self._module.parameters())
            self._stale = False
        return self._module

    def restore(self, averaged: Mapping, *, step: int) -> None:
        """Restores the average from the averaged module's weights (``ema.module.state_dict()``) and
        the number of :meth:`step` calls that made it, so that the decay schedule goes on from there.

        Examples:
            >>> import torch
            >>> net = torch.nn.Linear(2, 2)
            >>> ema = PolicyEMA(net)
            >>> ema.restore({"weight": torch.zeros(2, 2), "bias": torch.zeros(2)}, step=99)
            >>> ema.step()
            >>> round(ema.decay, 3), bool(ema.module.weight.abs().max() < net.weight.abs().max())
            (0.968, True)
        """
        self._module.load_state_dict(dict(averaged))
        self._ema.shadow_params = [p.detach().clone() for p in self._module.parameters()]
        self._ema.optimization_step = int(step)
        self._stale = False

    def state_dict(self) -> dict:
        return self._ema.state_dict()

    def load_state_dict(self, state: Mapping) -> None:
        self._ema.load_state_dict(dict(state))
        # checkpoints load on the CPU: the averages go where the policy is (diffusers keeps them as loaded)
        self._ema.to(device=next(self._module.parameters()).device)
        self._stale = True
