"""TorchRL transforms of torchrl_vg: the video model's subgoals as the policy's goals."""

from torchrl_vg.envs.transforms.video_subgoal import VideoSubgoalTransform

__all__ = ["VideoSubgoalTransform"]
