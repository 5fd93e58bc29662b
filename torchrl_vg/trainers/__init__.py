"""The training loop of Algorithm 1."""

from torchrl_vg.trainers.video_guided_trainer import VideoGuidedTrainer

__all__ = ["VideoGuidedTrainer"]
