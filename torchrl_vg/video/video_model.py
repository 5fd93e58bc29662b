"""The video model interface, kept importable from here: it lives in :mod:`torchrl_vg.video_model`, below
the envs that implement it (:class:`~torchrl_vg.envs.ObjectNavOracle`) and the transform that uses it.

Examples:
    >>> from torchrl_vg.video.video_model import VideoModel
    >>> VideoModel.num_frames
    7
"""

from torchrl_vg.video_model import VideoModel

__all__ = ["VideoModel"]
