import pytest
import torch

from torchrl_vg.data import record_expert_episodes
from torchrl_vg.data.demos import ExpertEpisode
from torchrl_vg.envs import make_metaworld_env
from torchrl_vg.video import AVDCVideoModel, NearestDemoVideoModel, RetrievalEditVideoModel
from torchrl_vg.video.training import LeaveOneOutPlans


def _text(texts):
    return torch.ones(len(texts), 1, 384)


def _model(size=16, **kwargs):
    return AVDCVideoModel("tiny", image_size=size, num_frames=3, text_encoder=_text, residual=True, prediction_type="sample", **kwargs)


def _predicts(model, frames, start):
    """Makes ``model``'s network predict the clean ``frames`` at every step, recording (step, noisy input)."""
    b, n = frames.shape[:2]
    x0 = frames.float().div(127.5).sub(1).reshape(b, 3 * n, *model.image_size) - model._base(start, n)
    calls = []

    def denoise(noisy, cond, t, text, reference=None):
        calls.append((int(t[0]), noisy.clone()))
        return x0.clone()

    model._denoise = denoise
    return x0, calls


def test_edit_runs_the_last_share_of_the_schedule_from_the_noised_init():
    model = _model(num_inference_steps=10)
    start = torch.randint(0, 256, (2, 3, 16, 16), dtype=torch.uint8)
    init = torch.randint(0, 256, (2, 3, 3, 16, 16), dtype=torch.uint8)
    x0, calls = _predicts(model, init, start)
    plan = model.generate(start, ["a", "b"], init=init, strength=0.3, generator=torch.Generator().manual_seed(0))
    # 3 of the 10 trailing DDIM steps, from the init noised to the first of them
    assert [t for t, _ in calls] == [29, 19, 9]
    noise = torch.randn(x0.shape, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(calls[0][1], model.noise_scheduler.add_noise(x0, noise, torch.tensor([29, 29])))
    # a network that predicts the init exactly returns it
    assert plan.dtype == torch.uint8 and (plan.int() - init.int()).abs().max() <= 1
    calls.clear()
    model.generate(start, ["a", "b"], init=init, strength=0.01)
    assert [t for t, _ in calls] == [9]  # at least one step
    calls.clear()
    model.generate(start, ["a", "b"], num_inference_steps=20, init=init, strength=1.0)
    assert len(calls) == 20 and calls[0][0] == 99


def test_edit_errors_name_the_value_and_the_fix():
    model = _model()
    start = torch.zeros(1, 3, 16, 16, dtype=torch.uint8)
    init = torch.zeros(1, 3, 3, 16, 16, dtype=torch.uint8)
    with pytest.raises(ValueError, match=r"strength=0 must be in \(0, 1\]"):
        model.generate(start, ["a"], init=init, strength=0)
    with pytest.raises(ValueError, match="strength=0.5 needs init="):
        model.generate(start, ["a"], strength=0.5)
    with pytest.raises(ValueError, match=r"init must hold 3 frames for each of the 1 start frames, got \(1, 2"):
        model.generate(start, ["a"], init=init[:, :2], strength=0.5)
    with pytest.raises(ValueError, match=r"init must be uint8"):
        model.generate(start, ["a"], init=init.float(), strength=0.5)
    demo = ExpertEpisode(torch.zeros(4, 3, 8, 8, dtype=torch.uint8), "t", "a")
    with pytest.raises(ValueError, match=r"retrieval demos are \(8, 8\) pixels but the video model makes \(16, 16\)"):
        RetrievalEditVideoModel(model, NearestDemoVideoModel([demo]))
    with pytest.raises(ValueError, match="strength=1.5 must be in"):
        RetrievalEditVideoModel(_model(8), NearestDemoVideoModel([demo]), strength=1.5)


@pytest.mark.metaworld
def test_edits_the_nearest_real_demo_plan_from_a_real_door_open_reset_frame():
    demos = record_expert_episodes("door-open-v3", 2, image_size=32, seed=0, progress=False)
    retrieval = NearestDemoVideoModel(demos, num_frames=3)
    model = _model(32, num_inference_steps=10)
    planner = RetrievalEditVideoModel(model, retrieval, strength=0.2)
    env = make_metaworld_env("door-open-v3", image_size=32, seed=5)
    try:
        start = env.reset()["pixels"][None]
    finally:
        env.close()
    retrieved = retrieval.generate(start, [env.task_text])
    _, calls = _predicts(model, retrieved, start)
    plan = planner.generate(start, [env.task_text])
    # the diffusion model ran 2 of its 10 steps on the retrieved demo plan, and a network that
    # predicts that plan returns it: the edit starts from the real demo's frames
    assert [t for t, _ in calls] == [19, 9]
    assert plan.shape == (1, 3, 3, 32, 32) and plan.dtype == torch.uint8
    assert (plan.int() - retrieved.int()).abs().max() <= 1
    assert planner.last_match == retrieval.last_match and planner.last_match[0][0] in (0, 1)
    # a closed-loop replan of the last frame: the whole plan edited, its last (completion) frame kept
    last = planner.generate(start, [env.task_text], num_frames=1)
    assert last.shape == (1, 1, 3, 32, 32) and (last[:, 0].int() - retrieved[:, -1].int()).abs().max() <= 1


def _square_episode(column: int, length: int = 10) -> ExpertEpisode:
    """A bright square that moves down one row per frame in its own column (the layout)."""
    frames = torch.zeros(length, 3, 16, 16, dtype=torch.uint8)
    for t in range(length):
        frames[t, :, t : t + 4, column : column + 4] = 255
    return ExpertEpisode(frames, "door-open-v3", "open the door")


def test_a_reference_plan_model_starts_as_its_reference_and_learns_the_layout_correction():
    torch.manual_seed(0)
    model = _model(num_inference_steps=5, reference_plan=True, cond_drop_prob=0.0)
    assert model.reference_plan and not _model().reference_plan
    episodes = [_square_episode(2), _square_episode(8)]
    plans = LeaveOneOutPlans(episodes, num_frames=3)
    reference = plans([(0, 0)])  # the other layout's plan
    assert plans.last_match == [(1, 0)]
    real = episodes[0].frames[[3, 6, 9]].unsqueeze(0)
    start = episodes[0].frames[:1]
    # an untrained model returns its reference exactly: the last convolution starts at zero
    untrained = model.generate(start, ["open the door"], reference=reference)
    assert (untrained.int() - reference.int()).abs().max() <= 1
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    for _ in range(150):
        loss = model.loss(real.expand(8, -1, -1, -1, -1), start.expand(8, -1, -1, -1), ["open the door"] * 8, reference=reference.expand(8, -1, -1, -1, -1))
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    with torch.no_grad():
        plan = model.generate(start, ["open the door"], reference=reference, generator=torch.Generator().manual_seed(0))
    error = lambda frames: (frames.float() - real.float()).div(127.5).square().mean().item()  # noqa: E731
    assert error(plan) < 0.5 * error(reference), (error(plan), error(reference))
    with pytest.raises(ValueError, match="plans from a reference plan: pass reference="):
        model.generate(start, ["open the door"])
    with pytest.raises(ValueError, match="reference= needs a video model built with reference_plan=True"):
        _model().generate(start, ["open the door"], reference=reference)
    with pytest.raises(ValueError, match=r"reference must hold 3 frames for each of the 1 start frames"):
        model.loss(real, start, ["open the door"], reference=reference[:, :2])


def test_reference_plan_training_checkpoint_and_planner(tmp_path):
    from torchrl_vg.video.training import load_video_model, train_video_model

    episodes = [_square_episode(c) for c in (0, 6, 12)]
    model = _model(num_inference_steps=2, reference_plan=True)
    stats = train_video_model(model, episodes, steps=3, out_dir=tmp_path, batch_size=2, sample_every=2, ckpt_every=10, progress=False)
    assert stats["steps"] == 3 and (tmp_path / "samples" / "step_000002.png").exists()
    loaded = load_video_model(tmp_path / "video_model.pt", text_encoder=_text)
    assert loaded.reference_plan
    planner = RetrievalEditVideoModel(loaded, NearestDemoVideoModel(episodes, num_frames=3))
    assert planner.strength == 1.0  # a reference_plan model samples from noise beside the retrieved plan
    assert planner.generate(episodes[1].frames[:2], ["open the door"] * 2).shape == (2, 3, 3, 16, 16)
    assert planner.last_match == [(1, 0), (1, 1)]
    with pytest.raises(ValueError, match="needs >= 2 demos of each task, got {.open the door.: 1}"):
        train_video_model(_model(reference_plan=True), episodes[:1], steps=1, out_dir=tmp_path / "b", progress=False)
