"""The denoising loss of the chunked diffusion actor (Diffusion Policy's epsilon-prediction MSE).

For a relabelled batch ``(x_t, x_{t+h}, a_{t:t+h})``: normalise the chunk, draw a DDPM step and
noise, and regress the actor's noise prediction on the noise, given the observation and the goal.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives.common import LossModule

from torchrl_vg import keys
from torchrl_vg.modules.chunked_diffusion_actor import ChunkedDiffusionActor
from torchrl_vg.modules.goal_augmentation import GoalAugmentation


class ChunkedDiffusionLoss(LossModule):
    """Noise-prediction MSE on the normalised action chunk, masked by ``action_is_pad`` if present.

    Args:
        actor: the :class:`~torchrl_vg.modules.ChunkedDiffusionActor` to train.

    Keyword Args:
        goal_augment: a :class:`~torchrl_vg.modules.GoalAugmentation` that corrupts the batch's goal
            frames before they are encoded (training only; ``None``: the paper's real hindsight goals).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from torchrl_vg.modules import ChunkedDiffusionActor
        >>> actor = ChunkedDiffusionActor(Bounded(-1.0, 1.0, shape=(4,)), image_size=32, preset="small")
        >>> loss_fn = ChunkedDiffusionLoss(actor)
        >>> batch = TensorDict({"pixels": torch.zeros(8, 3, 32, 32, dtype=torch.uint8),
        ...     "goal_pixels": torch.zeros(8, 3, 32, 32, dtype=torch.uint8),
        ...     "action_chunk": torch.rand(8, 16, 4) * 2 - 1}, [8])
        >>> loss = loss_fn(batch)
        >>> loss["loss_diffusion"].backward()
        >>> from torchrl_vg.modules import GoalAugmentation
        >>> ChunkedDiffusionLoss(actor, goal_augment=GoalAugmentation("blur+noise"))(batch)["loss_diffusion"].shape
        torch.Size([])
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys.

        Attributes:
            pixels: the observation image x_t (uint8).
            goal_pixels: the goal image x_{t+h} (uint8).
            action_chunk: the target actions a_t .. a_{t+h-1}, env units.
            action_is_pad: optional bool ``[B, h]`` mask of padded steps, left out of the loss.
        """

        pixels: NestedKey = keys.PIXELS
        goal_pixels: NestedKey = keys.GOAL_PIXELS
        action_chunk: NestedKey = keys.ACTION_CHUNK
        action_is_pad: NestedKey = keys.ACTION_IS_PAD

    default_keys = _AcceptedKeys
    out_keys = ["loss_diffusion"]

    def __init__(self, actor: ChunkedDiffusionActor, *, goal_augment: GoalAugmentation | None = None) -> None:
        super().__init__()
        # A plain submodule, not convert_to_functional: the optimiser and the EMA then see the
        # actor's own parameters.
        self.actor = actor
        self.goal_augment = goal_augment

    @property
    def in_keys(self) -> list[NestedKey]:
        k = self.tensor_keys
        return [k.pixels, k.goal_pixels, k.action_chunk] if self.actor.goal_conditioned else [k.pixels, k.action_chunk]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        k = self.tensor_keys
        target = tensordict.get(k.action_chunk)
        actor = self.actor
        if target.shape[-2:] != (actor.horizon, actor.action_dim):
            raise ValueError(
                f"action_chunk of shape {tuple(target.shape)} does not match the actor's "
                f"[horizon={actor.horizon}, action_dim={actor.action_dim}]"
            )
        clean = actor.normalize(target.float())
        noise = torch.randn_like(clean)
        steps = torch.randint(0, actor.num_train_timesteps, (clean.shape[0],), device=clean.device)
        noisy = actor.noise_scheduler.add_noise(clean, noise, steps)
        goal = tensordict.get(k.goal_pixels) if actor.goal_conditioned else None
        if goal is not None and self.goal_augment is not None:
            goal = self.goal_augment(goal)
        cond = actor.condition(tensordict.get(k.pixels), goal)
        error = (actor.predict_noise(noisy, steps, cond) - noise).pow(2)
        pad = tensordict.get(k.action_is_pad, None)
        if pad is None:
            loss = error.mean()
        else:
            keep = (~pad.bool()).unsqueeze(-1).expand_as(error).float()
            loss = (error * keep).sum() / keep.sum().clamp_min(1.0)
        return TensorDict({"loss_diffusion": loss}, [])
