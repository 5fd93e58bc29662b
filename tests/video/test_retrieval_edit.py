import pytest
import torch

from torchrl_vg.data import record_expert_episodes
from torchrl_vg.data.demos import ExpertEpisode
from torchrl_vg.envs import make_metaworld_env
from torchrl_vg.video import AVDCVideoModel, NearestDemoVideoModel, RetrievalEditVideoModel


def _text(texts):
    return torch.ones(len(texts), 1, 384)


def _model(size=16, **kwargs):
    return AVDCVideoModel("tiny", image_size=size, num_frames=3, text_encoder=_text, residual=True, prediction_type="sample", **kwargs)


def _predicts(model, frames, start):
    """Makes ``model``'s network predict the clean ``frames`` at every step, recording (step, noisy input)."""
    b, n = frames.shape[:2]
    x0 = frames.float().div(127.5).sub(1).reshape(b, 3 * n, *model.image_size) - model._base(start, n)
    calls = []

    def denoise(noisy, cond, t, text):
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
