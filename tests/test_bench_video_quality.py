import pytest
import torch

from tests._scripts import load_script


def _bench():
    return load_script("bench/video_quality.py")


def _episode(n: int = 21) -> torch.Tensor:
    """Frames whose content changes monotonically: a bright square sliding right over a grey field."""
    frames = torch.full((n, 3, 8, 24), 90, dtype=torch.uint8)
    for i in range(n):
        frames[i, :, 2:6, i : i + 4] = 250
    return frames


def test_plan_progress_follows_the_episode_and_not_a_copy_of_the_start():
    progress = _bench().plan_progress
    episode = _episode()
    real = episode[torch.linspace(0, 20, 7).round().long()][1:]
    assert torch.allclose(progress(real, episode), torch.tensor([3, 7, 10, 13, 17, 20]) / 20, atol=1e-6)
    assert progress(episode[:1].expand(6, -1, -1, -1), episode).tolist() == [0.0] * 6
    assert progress(real.flip(0), episode).tolist() == progress(real, episode).flip(0).tolist()  # a plan run backwards reads backwards


def test_plan_progress_of_a_noisy_plan_is_its_nearest_frame():
    episode = _episode()
    noisy = (episode[[5, 15]].float() + torch.randn(2, 3, 8, 24, generator=torch.Generator().manual_seed(0)) * 10).clamp(0, 255).to(torch.uint8)
    assert _bench().plan_progress(noisy, episode).tolist() == [0.25, 0.75]


def test_layout_pool_tells_a_plan_of_its_own_layout_from_one_of_another():
    left, right = _episode(), _episode().flip(-1)  # the same motion, mirrored: another layout
    pool = _bench().LayoutPool([left, right])
    plan = left[[5, 10, 15]]
    assert pool.match(plan, 0) == 1.0
    assert pool.match(plan, 1) == 0.0


def test_a_refining_runs_last_weights_are_scored_as_a_checkpoint_beside_the_model_it_started_from(tmp_path):
    import json



    from torchrl_vg.modules import PolicyEMA
    from torchrl_vg.video import AVDCVideoModel, VideoModelRefiner
    from torchrl_vg.video.training import load_video_model, save_video_model

    bench = load_script("bench/video_quality.py")
    text = lambda texts: torch.ones(len(texts), 1, 384)  # noqa: E731
    model = AVDCVideoModel("tiny", image_size=8, num_frames=2, text_encoder=text)
    base = tmp_path / "base.pt"
    save_video_model(model, PolicyEMA(model), torch.optim.Adam(model.parameters()), 0, base)
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"video": {"model": str(base)}}))
    refiner = VideoModelRefiner(model, every=1, steps=2, batch_size=2, min_episodes=1)
    refiner.observe(torch.randint(0, 255, (5, 3, 8, 8), dtype=torch.uint8), True, "open the door")
    torch.save({"refiner": refiner.state_dict()}, run / "checkpoints" / "trainer.pt")
    found, refined = bench.refined_checkpoint(run)
    assert found == base and refined == run / "refined_video_model.pt"
    before, after = load_video_model(base, text_encoder=text), load_video_model(refined, text_encoder=text)
    assert any(not torch.equal(a, b) for a, b in zip(before.net.state_dict().values(), after.net.state_dict().values()))
    assert torch.load(refined, weights_only=True)["refined"]["rounds"] == 1
    torch.save({}, run / "checkpoints" / "trainer.pt")
    with pytest.raises(SystemExit, match="holds no refined video model"):
        bench.refined_checkpoint(run)
