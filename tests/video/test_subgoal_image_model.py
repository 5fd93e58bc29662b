import pytest
import torch

from torchrl_vg.data.demos import ExpertEpisode
from torchrl_vg.video import AVDCVideoModel, SubgoalImageModel
from torchrl_vg.video.subgoal_image_model import (
    is_subgoal_image_checkpoint,
    load_subgoal_image_model,
    sample_subgoal_pairs,
    train_subgoal_image_model,
)
from torchrl_vg.video.training import load_video_model, train_video_model

TASK = "open the door"


def text(texts):
    """A fixed 384-d 'embedding' per task (tests need no language model)."""
    return torch.stack([torch.full((1, 384), float(len(t) % 7)) for t in texts])


def tiny(**kwargs):
    return SubgoalImageModel("tiny", **{"image_size": 8, "num_frames": 3, "text_encoder": text, "num_inference_steps": 2, **kwargs})


def ramp_episode(length=40, size=8):
    """Frame t is the value t everywhere: a pair's values tell its frames."""
    return ExpertEpisode(torch.arange(length, dtype=torch.uint8).view(length, 1, 1, 1).expand(length, 3, size, size).contiguous(), "t", TASK)


def test_generate_and_loss_shapes_and_dtypes():
    model = tiny()
    start = torch.randint(0, 256, (2, 3, 8, 8), dtype=torch.uint8)
    plan = model.generate(start, [TASK] * 2, generator=torch.Generator().manual_seed(0))
    assert plan.shape == (2, 3, 3, 8, 8) and plan.dtype == torch.uint8
    assert model.generate(start, [TASK] * 2, num_frames=5).shape == (2, 5, 3, 8, 8)
    assert model.image_size == (8, 8) and model.num_frames == 3
    loss = model.loss(start, start, [TASK] * 2)
    assert loss.shape == () and loss.dtype == torch.float32 and torch.isfinite(loss)
    again = model.generate(start, [TASK] * 2, generator=torch.Generator().manual_seed(0))
    assert torch.equal(model.eval().generate(start, [TASK] * 2, generator=torch.Generator().manual_seed(0)), again)


def test_a_plan_is_made_one_subgoal_at_a_time_each_from_the_last(monkeypatch):
    model = tiny(num_frames=4)
    seen = []

    def edit(pixels, tasks, *, num_frames=None, **kwargs):  # a stand-in editor: the subgoal is the frame plus one
        seen.append((pixels.clone(), num_frames))
        return (pixels + 1).unsqueeze(1)

    monkeypatch.setattr(model.editor, "generate", edit)
    start = torch.full((2, 3, 8, 8), 10, dtype=torch.uint8)
    plan = model.generate(start, [TASK] * 2)
    # the VideoModel contract: T frames after the start frame, which is not among them
    assert plan[:, :, 0, 0, 0].tolist() == [[11, 12, 13, 14]] * 2
    assert [n for _, n in seen] == [1] * 4 and torch.equal(seen[0][0], start) and torch.equal(seen[2][0], plan[:, 1])


def test_pairs_are_frames_k_steps_apart_clamped_at_the_episode_s_end():
    ep = ramp_episode(30)
    now, later, tasks = sample_subgoal_pairs([ep], 256, (3, 5), shift=0, generator=torch.Generator().manual_seed(0))
    t, target = now[:, 0, 0, 0].long(), later[:, 0, 0, 0].long()
    ahead = target - t
    assert bool(((t + ahead == 29) | ((ahead >= 3) & (ahead <= 5))).all()) and set(ahead[t < 24].tolist()) == {3, 4, 5}
    assert int(t.max()) == 28 and bool((target[t >= 26] == 29).all())  # the success frame is a target, never a start
    assert tasks == [TASK] * 256
    first, _, _ = sample_subgoal_pairs([ep], 64, 4, shift=0, first_frame_prob=1.0)
    assert bool((first == 0).all())
    shifted, shifted_later, _ = sample_subgoal_pairs([ep], 8, 4, shift=2, generator=torch.Generator().manual_seed(1))
    assert shifted.shape == (8, 3, 8, 8) and shifted.dtype == torch.uint8 and shifted_later.dtype == torch.uint8


def test_a_tiny_model_s_loss_goes_down_on_a_fixed_pair():
    torch.manual_seed(0)
    model = tiny(residual=True, prediction_type="sample", cond_drop_prob=0.0)
    current = torch.randint(0, 256, (4, 3, 8, 8), dtype=torch.uint8)
    subgoal = current.roll(2, dims=-1)

    def held_out_loss():
        torch.manual_seed(123)  # the same noise and steps every time
        with torch.no_grad():
            return sum(model.loss(current, subgoal, [TASK] * 4).item() for _ in range(8)) / 8

    before = held_out_loss()
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    for _ in range(40):
        loss = model.loss(current, subgoal, [TASK] * 4)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert held_out_loss() < 0.7 * before


def test_checkpoint_round_trip_and_resume(tmp_path):
    model = tiny(subgoal_steps=(2, 3))
    episodes = [ExpertEpisode(torch.randint(0, 256, (12, 3, 8, 8), dtype=torch.uint8), "t", TASK)]
    stats = train_subgoal_image_model(model, episodes, steps=3, out_dir=tmp_path, batch_size=2, progress=False, sample_every=2)
    path = tmp_path / "subgoal_image_model.pt"
    assert stats["steps"] == 3 and is_subgoal_image_checkpoint(path)
    assert (tmp_path / "samples" / "step_000002.png").is_file() and (tmp_path / "generated_vs_real.png").is_file()
    assert not list(tmp_path.glob("*.partial")) and not list(tmp_path.glob("*.editor"))
    loaded = load_subgoal_image_model(path, text_encoder=text, num_inference_steps=2)
    assert (loaded.subgoal_steps, loaded.num_frames, loaded.image_size, loaded.training) == ((2, 3), 3, (8, 8), False)
    trained = load_subgoal_image_model(path, text_encoder=text, use_ema=False)
    assert all(torch.equal(a, b) for a, b in zip(trained.editor.state_dict().values(), model.editor.state_dict().values()))
    start = torch.randint(0, 256, (1, 3, 8, 8), dtype=torch.uint8)
    plans = [loaded.generate(start, [TASK], generator=torch.Generator().manual_seed(0)) for _ in range(2)]
    assert torch.equal(*plans)
    # resume goes on from step 3; another k range is refused
    assert train_subgoal_image_model(tiny(subgoal_steps=(2, 3)), episodes, steps=4, out_dir=tmp_path, batch_size=2, resume=True,
                                     progress=False)["steps"] == 4
    with pytest.raises(ValueError, match=r"trained with subgoal_steps=\(2, 3\), not \(4, 6\)"):
        train_subgoal_image_model(tiny(subgoal_steps=(4, 6)), episodes, steps=5, out_dir=tmp_path, batch_size=2, resume=True, progress=False)
    with pytest.raises(FileExistsError, match="pass resume=True"):
        train_subgoal_image_model(tiny(subgoal_steps=(2, 3)), episodes, steps=5, out_dir=tmp_path, batch_size=2, progress=False)


def test_wrong_and_corrupt_checkpoints_are_named_in_one_line(tmp_path):
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match=r"corrupt.pt is not a readable subgoal image model checkpoint \(UnpicklingError\); give a checkpoint that train_subgoal_image_model wrote$") as err:
        load_subgoal_image_model(corrupt)
    assert "\n" not in str(err.value)
    assert not is_subgoal_image_checkpoint(corrupt)
    with pytest.raises(FileNotFoundError, match="no subgoal image model checkpoint at"):
        load_subgoal_image_model(tmp_path / "missing.pt")
    video = AVDCVideoModel("tiny", image_size=8, num_frames=2, text_encoder=text, num_inference_steps=2)
    episodes = [ExpertEpisode(torch.randint(0, 256, (6, 3, 8, 8), dtype=torch.uint8), "t", TASK)]
    train_video_model(video, episodes, steps=1, out_dir=tmp_path / "video", batch_size=2, progress=False)
    assert not is_subgoal_image_checkpoint(tmp_path / "video" / "video_model.pt")
    with pytest.raises(ValueError, match="holds a video model, not a subgoal image model: load it with load_video_model"):
        load_subgoal_image_model(tmp_path / "video" / "video_model.pt")
    with pytest.raises(ValueError, match="holds a video model, not a subgoal image model; use another out_dir"):
        (tmp_path / "video" / "subgoal_image_model.pt").write_bytes((tmp_path / "video" / "video_model.pt").read_bytes())
        train_subgoal_image_model(tiny(), episodes, steps=2, out_dir=tmp_path / "video", resume=True, progress=False)
    assert load_video_model(tmp_path / "video" / "video_model.pt", text_encoder=text).num_frames == 2


def test_bad_inputs_are_named():
    for steps in (0, (5, 2), (1, 2, 3), (1.5, 2)):
        with pytest.raises(ValueError, match="subgoal_steps=.* must be a positive int or a \\(low, high\\) range"):
            tiny(subgoal_steps=steps)
    with pytest.raises(ValueError, match="num_frames=0 must be a positive int"):
        tiny(num_frames=0)
    with pytest.raises(ValueError, match="reference_plan=True is a video model's option"):
        tiny(reference_plan=True)
    with pytest.raises(ValueError, match="preset='huge' is unknown"):
        SubgoalImageModel("huge")
    model = tiny()
    with pytest.raises(ValueError, match=r"start frames must be uint8 \[B, 3, H, W\], got torch.float32"):
        model.generate(torch.zeros(1, 3, 8, 8), [TASK])
    with pytest.raises(ValueError, match="tasks must be a list of 2 strings"):
        model.generate(torch.zeros(2, 3, 8, 8, dtype=torch.uint8), TASK)
    with pytest.raises(ValueError, match=r"pixels must be uint8 \[..., 3, 8, 8\], got torch.uint8 \(1, 3, 16, 16\)"):
        model.generate(torch.zeros(1, 3, 16, 16, dtype=torch.uint8), [TASK])
    with pytest.raises(ValueError, match="num_frames=-1 must be a positive int"):
        model.generate(torch.zeros(1, 3, 8, 8, dtype=torch.uint8), [TASK], num_frames=-1)
    with pytest.raises(ValueError, match=r"subgoal must be uint8 \[B, 3, H, W\]"):
        model.loss(torch.zeros(1, 3, 8, 8, dtype=torch.uint8), torch.zeros(1, 1, 3, 8, 8, dtype=torch.uint8), [TASK])
    with pytest.raises(ValueError, match="no demo episodes"):
        sample_subgoal_pairs([], 2, 3)


@pytest.mark.metaworld
def test_on_real_door_open_frames_it_trains_and_plans_inside_the_subgoal_transform(tmp_path):
    from torchrl.envs import TransformedEnv

    from torchrl_vg.data import record_expert_episodes
    from torchrl_vg.envs import make_metaworld_env
    from torchrl_vg.envs.transforms import VideoSubgoalTransform

    demos = record_expert_episodes("door-open-v3", 1, image_size=32, seed=0, progress=False).episodes
    ep = demos[0]
    now, later, _ = sample_subgoal_pairs(demos, 16, (10, 14), shift=0, generator=torch.Generator().manual_seed(0))
    frames = ep.frames.reshape(len(ep), -1)
    index = lambda x: [int((frames == f.reshape(1, -1)).all(1).nonzero()[0]) for f in x]  # noqa: E731 - each frame's step
    ahead = [b - a for a, b in zip(index(now), index(later))]
    assert all(10 <= d <= 14 or b == len(ep) - 1 for d, b in zip(ahead, index(later)))  # real frames, k steps apart

    model = SubgoalImageModel("tiny", image_size=32, num_frames=3, text_encoder=text, num_inference_steps=2, closed_loop=True)
    train_subgoal_image_model(model, demos, steps=2, out_dir=tmp_path, batch_size=2, progress=False)
    env = TransformedEnv(make_metaworld_env("door-open-v3", image_size=32, seed=0, max_episode_steps=20),
                         VideoSubgoalTransform(model.eval(), steps_per_subgoal=2, seed=0))
    td = env.rollout(5)
    assert td["goal_pixels"].shape == (5, 3, 32, 32) and td["goal_pixels"].dtype == torch.uint8
    assert env.transform.replan_each_subgoal and env.transform.n_plans == 3  # the reset's plan, then a replan at each new subgoal
    env.close()
