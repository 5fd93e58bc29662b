import pytest
import torch

from torchrl_vg.video import AVDCVideoModel, ResizedVideoModel, VideoModel
from torchrl_vg.video.resized import resize_frames
from torchrl_vg.video.training import check_video_model


class _Probe(VideoModel):
    """Plans its start frame, brightened, and records what it was given."""

    image_size = (8, 8)

    def generate(self, pixels, tasks, *, num_frames=None, generator=None):
        self.check_inputs(pixels, tasks)
        self.seen = pixels
        return (pixels.unsqueeze(1).expand(-1, num_frames or self.num_frames, -1, -1, -1) // 2 + 100).contiguous()


def test_start_frames_are_averaged_down_and_plans_come_back_at_the_env_size():
    probe = _Probe()
    model = ResizedVideoModel(probe, image_size=16)
    start = torch.randint(0, 256, (2, 3, 16, 16), dtype=torch.uint8)
    plan = model.generate(start, ["t", "t"], num_frames=3)
    assert plan.shape == (2, 3, 3, 16, 16) and plan.dtype == torch.uint8
    assert torch.equal(probe.seen, start.float().view(2, 3, 8, 2, 8, 2).mean((3, 5)).round().to(torch.uint8))
    # a constant plan stays constant when resized up
    flat = ResizedVideoModel(probe, image_size=16).generate(torch.full((1, 3, 16, 16), 50, dtype=torch.uint8), ["t"])
    assert bool((flat == 125).all())
    with pytest.raises(ValueError, match=r"do not match ResizedVideoModel's image_size=\(16, 16\)"):
        model.generate(torch.zeros(1, 3, 8, 8, dtype=torch.uint8), ["t"])


def test_resize_frames_keeps_shape_and_refuses_float():
    frames = torch.randint(0, 256, (4, 3, 32, 32), dtype=torch.uint8)
    assert resize_frames(frames, 32) is frames
    assert resize_frames(resize_frames(frames, 16), 32).shape == frames.shape
    with pytest.raises(ValueError, match="must be uint8"):
        resize_frames(frames.float(), 16)


def test_the_start_up_check_reads_the_wrapper_size():
    small = AVDCVideoModel("tiny", image_size=8, num_frames=2, text_encoder=lambda t: torch.ones(len(t), 1, 384))
    check_video_model(ResizedVideoModel(small, 16), 16, name="video=x", text_fix="-")
    with pytest.raises(ValueError, match=r"plans \(8, 8\) frames but env.image_size=16"):
        check_video_model(small, 16, name="video=x", text_fix="-")
