"""Collectors: random and video-guided exploration on the paper's schedule."""

from torchrl_vg.collectors.video_guided_collector import ModeStats, VideoGuidedCollector

__all__ = ["ModeStats", "VideoGuidedCollector"]
