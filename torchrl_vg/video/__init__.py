"""Video models: the interface, an AVDC-style diffusion model, any diffusers image-to-video pipeline, the Meta-World oracle, retrieval from demos and its edit, a lower-resolution planner, the consensus of several plans, SuSIE-style subgoal images, text encoders, refinement on the agent's successes."""

from torchrl_vg.video.avdc_unet import AVDCUnet, AVDCUnetConfig
from torchrl_vg.video.avdc_video_model import AVDCVideoModel
from torchrl_vg.video.consensus import ConsensusVideoModel
from torchrl_vg.video.diffusers_video_model import DiffusersVideoModel
from torchrl_vg.video.nearest_demo import NearestDemoVideoModel
from torchrl_vg.video.oracle import OracleVideoModel
from torchrl_vg.video.refine import VideoModelRefiner
from torchrl_vg.video.resized import ResizedVideoModel
from torchrl_vg.video.retrieval_edit import RetrievalEditVideoModel
from torchrl_vg.video.subgoal_image_model import SubgoalImageModel
from torchrl_vg.video.text import CLIPTextEncoder, MiniLMTextEncoder
from torchrl_vg.video_model import VideoModel

__all__ = ["AVDCUnet", "AVDCUnetConfig", "AVDCVideoModel", "CLIPTextEncoder", "ConsensusVideoModel", "DiffusersVideoModel", "MiniLMTextEncoder", "NearestDemoVideoModel", "OracleVideoModel", "ResizedVideoModel", "RetrievalEditVideoModel", "SubgoalImageModel", "VideoModel", "VideoModelRefiner"]
