"""Video models: the interface and the Meta-World oracle."""

from torchrl_vg.video.oracle import OracleVideoModel
from torchrl_vg.video.video_model import VideoModel

__all__ = ["OracleVideoModel", "VideoModel"]
