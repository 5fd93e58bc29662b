"""The training loop of Algorithm 1."""

from torchrl_vg.trainers.video_guided_trainer import VideoGuidedTrainer, checkpoint_folder

__all__ = ["VideoGuidedTrainer", "checkpoint_folder"]
