"""Losses (TorchRL ``LossModule``s) of the policies."""

from torchrl_vg.objectives.chunked_diffusion_loss import ChunkedDiffusionLoss
from torchrl_vg.objectives.goal_conditioned_bc_loss import GoalConditionedBCLoss

__all__ = ["ChunkedDiffusionLoss", "GoalConditionedBCLoss"]
