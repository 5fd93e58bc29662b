"""The loss of the single-action goal-conditioned policy: MSE (continuous) or cross-entropy (discrete)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives.common import LossModule

from torchrl_vg import keys
from torchrl_vg.modules.goal_augmentation import GoalAugmentation
from torchrl_vg.modules.goal_conditioned_mlp_actor import GoalConditionedMLPActor


class GoalConditionedBCLoss(LossModule):
    """Regresses (or classifies) the action taken from ``x_t`` towards ``x_goal``.

    With hindsight-relabelled replay batches the target is the first action of the slice:
    ``batch["action"] = batch["action_chunk"][:, 0]``.

    Args:
        actor: a :class:`~torchrl_vg.modules.GoalConditionedMLPActor`.

    Keyword Args:
        goal_augment: a :class:`~torchrl_vg.modules.GoalAugmentation` applied to the batch's goal
            frames before they are encoded (``None``: the real hindsight goals, the paper's).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from torchrl_vg.modules import GoalConditionedMLPActor
        >>> actor = GoalConditionedMLPActor(Bounded(-1.0, 1.0, shape=(4,)), image_size=32, encoder="small")
        >>> batch = TensorDict({"pixels": torch.zeros(8, 3, 32, 32, dtype=torch.uint8),
        ...     "goal_pixels": torch.zeros(8, 3, 32, 32, dtype=torch.uint8), "action": torch.zeros(8, 4)}, [8])
        >>> GoalConditionedBCLoss(actor)(batch)["loss_bc"].shape
        torch.Size([])
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys.

        Attributes:
            pixels: the observation image (uint8).
            goal_pixels: the goal image (uint8).
            action: the target action (env units; an index or one-hot vector when discrete).
            action_chunk: a relabelled replay batch's chunk, whose first action is the target when the
                batch has no ``action``.
        """

        pixels: NestedKey = keys.PIXELS
        goal_pixels: NestedKey = keys.GOAL_PIXELS
        action: NestedKey = keys.ACTION
        action_chunk: NestedKey = keys.ACTION_CHUNK

    default_keys = _AcceptedKeys
    out_keys = ["loss_bc"]

    def __init__(self, actor: GoalConditionedMLPActor, *, goal_augment: GoalAugmentation | None = None) -> None:
        super().__init__()
        self.actor = actor
        self.goal_augment = goal_augment

    @property
    def in_keys(self) -> list[NestedKey]:
        k = self.tensor_keys
        return [k.pixels, k.goal_pixels, k.action]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        k = self.tensor_keys
        goal = tensordict.get(k.goal_pixels) if self.actor.goal_conditioned else None
        if goal is not None and self.goal_augment is not None:
            goal = self.goal_augment(goal)
        task_id = tensordict.get(keys.TASK_ID, None) if self.actor.task_features is not None else None  # multi-task BC
        out = self.actor.head(tensordict.get(k.pixels), goal, task_id)
        target = tensordict.get(k.action, None)
        if target is None:  # a relabelled replay batch: the first action of the slice's chunk
            target = tensordict.get(k.action_chunk)[:, 0]
        if self.actor.discrete:
            index = target.argmax(-1) if self.actor.one_hot else target.reshape(-1).long()
            loss = torch.nn.functional.cross_entropy(out, index)
        else:
            if target.shape != out.shape:  # a [B, 1] target would broadcast silently against [B, action_dim]
                raise ValueError(f"action of shape {tuple(target.shape)} does not match the actor's [batch, action_dim={out.shape[-1]}]")
            loss = torch.nn.functional.mse_loss(out, self.actor.normalize(target.float()))
        return TensorDict({"loss_bc": loss}, [])
