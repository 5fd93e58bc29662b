"""The training loop of Algorithm 1, and the lock that keeps one run per folder."""

from torchrl_vg.trainers.run_lock import RunLock, RunLockedError
from torchrl_vg.trainers.video_guided_trainer import VideoGuidedTrainer, checkpoint_folder

__all__ = ["RunLock", "RunLockedError", "VideoGuidedTrainer", "checkpoint_folder"]
