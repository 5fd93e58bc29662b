import pytest
import torch

from torchrl_vg.data.demos import ExpertEpisode
from torchrl_vg.video import AVDCVideoModel
from torchrl_vg.video.training import load_video_model, train_video_model

_TEXT = lambda texts: torch.ones(len(texts), 1, 384)  # noqa: E731


def _train(tmp_path, device):
    ep = ExpertEpisode(torch.randint(0, 255, (6, 3, 8, 8), dtype=torch.uint8, generator=torch.Generator().manual_seed(0)), "t", "open the door")
    model = AVDCVideoModel("tiny", image_size=8, num_frames=2, text_encoder=_TEXT, num_inference_steps=2)
    stats = train_video_model(model, [ep], steps=2, out_dir=tmp_path, batch_size=2, progress=False, device=device)
    return model, stats


def test_training_moves_the_model_and_its_checkpoint_loads_on_the_cpu(tmp_path):
    model, stats = _train(tmp_path, "cpu")
    assert stats["steps"] == 2 and next(model.parameters()).device.type == "cpu"
    loaded = load_video_model(tmp_path / "video_model.pt", text_encoder=_TEXT)
    assert loaded.generate(torch.zeros(1, 3, 8, 8, dtype=torch.uint8), ["open the door"]).shape == (1, 2, 3, 8, 8)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_training_on_cuda_takes_cpu_clips_and_plans_come_back_to_the_cpu(tmp_path):
    model, stats = _train(tmp_path, "cuda")
    assert stats["steps"] == 2 and next(model.parameters()).device.type == "cuda"
    plan = model.generate(torch.zeros(1, 3, 8, 8, dtype=torch.uint8), ["open the door"])
    assert plan.device.type == "cpu" and plan.dtype == torch.uint8
    loaded = load_video_model(tmp_path / "video_model.pt", text_encoder=_TEXT)  # a GPU checkpoint on the CPU
    assert next(loaded.parameters()).device.type == "cpu"
