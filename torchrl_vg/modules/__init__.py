"""Networks and policies: the goal-conditioned chunked diffusion actor and its parts."""

from torchrl_vg.modules.chunked_diffusion_actor import PRESETS, ChunkedDiffusionActor, PolicyPreset
from torchrl_vg.modules.conditional_unet1d import ConditionalUnet1D
from torchrl_vg.modules.ema import PolicyEMA
from torchrl_vg.modules.goal_augmentation import GoalAugmentation
from torchrl_vg.modules.goal_conditioned_mlp_actor import GoalConditionedMLPActor
from torchrl_vg.modules.image_encoder import ImageEncoder, SpatialSoftmax

__all__ = ["PRESETS", "ChunkedDiffusionActor", "ConditionalUnet1D", "GoalAugmentation", "GoalConditionedMLPActor", "ImageEncoder", "PolicyEMA", "PolicyPreset", "SpatialSoftmax"]
