import pytest
import torch

from torchrl_vg.data import record_expert_episodes
from torchrl_vg.data.demos import ExpertEpisode
from torchrl_vg.envs import make_metaworld_env
from torchrl_vg.video import NearestDemoVideoModel
from torchrl_vg.video.training import episode_keyframes


def _layout_episode(column: int, text: str = "open the door", length: int = 12) -> ExpertEpisode:
    """A bright square that moves down one row per frame, in its own column (the layout)."""
    frames = torch.zeros(length, 3, 16, 16, dtype=torch.uint8)
    for t in range(length):
        frames[t, :, t : t + 4, column : column + 4] = 255
    return ExpertEpisode(frames, "door-open-v3", text)


def test_retrieves_the_nearest_layout_and_frame_and_its_continuation():
    episodes = [_layout_episode(c) for c in (0, 6, 12)]
    model = NearestDemoVideoModel(episodes, num_frames=4, key_size=16)
    query = episodes[1].frames[[3]].clone()
    query[:, :, 0, 0] = 40  # a little noise: still nearest to layout 1, frame 3
    plan = model.generate(query, ["open the door"])
    assert model.last_match == [(1, 3)]
    assert plan.dtype == torch.uint8 and plan.shape == (1, 4, 3, 16, 16)
    assert torch.equal(plan[0], episode_keyframes(episodes[1], 4, 3)[1:])
    assert torch.equal(plan[0, -1], episodes[1].frames[-1])  # the plan ends at the demo's success frame


def test_each_task_text_searches_only_its_own_demos_and_batches_are_independent():
    episodes = [_layout_episode(0, "open the door"), _layout_episode(12, "press the handle")]
    model = NearestDemoVideoModel(episodes, num_frames=2, key_size=8)
    start = episodes[0].frames[[0, 0]]  # layout 0's frame, asked for both tasks
    model.generate(start, ["open the door", "press the handle"])
    assert [e for e, _ in model.last_match] == [0, 1]
    assert model.generate(start, ["open the door"] * 2, num_frames=5).shape == (2, 5, 3, 16, 16)


def test_frame_stride_keeps_the_last_frame_and_shrinks_the_index():
    ep = _layout_episode(0, length=10)
    model = NearestDemoVideoModel([ep], frame_stride=4, key_size=4)
    assert model.index["open the door"][1][:, 1].tolist() == [0, 4, 8, 9]
    model.generate(ep.frames[[9]], ["open the door"])
    assert model.last_match == [(0, 9)]


def test_bad_input_errors_name_the_value_and_the_fix():
    ep = _layout_episode(0)
    with pytest.raises(ValueError, match="no demo episodes"):
        NearestDemoVideoModel([])
    with pytest.raises(ValueError, match=r"demo 1 .* \(8, 8\) pixels .* one image_size"):
        NearestDemoVideoModel([ep, ExpertEpisode(torch.zeros(3, 3, 8, 8, dtype=torch.uint8), "t", "open the door")])
    with pytest.raises(ValueError, match="key_size=0"):
        NearestDemoVideoModel([ep], key_size=0)
    model = NearestDemoVideoModel([ep])
    with pytest.raises(ValueError, match="no demos of task 'press the handle'.*'open the door'"):
        model.generate(ep.frames[:1], ["press the handle"])
    with pytest.raises(ValueError, match=r"start frames are \(32, 32\) pixels but the demos are \(16, 16\)"):
        model.generate(torch.zeros(1, 3, 32, 32, dtype=torch.uint8), ["open the door"])
    with pytest.raises(ValueError, match="uint8"):
        model.generate(ep.frames[:1].float(), ["open the door"])


@pytest.mark.metaworld
def test_plans_from_a_real_door_open_reset_frame():
    demos = record_expert_episodes("door-open-v3", 2, image_size=32, seed=0, progress=False)
    model = NearestDemoVideoModel(demos)
    env = make_metaworld_env("door-open-v3", image_size=32, seed=5)
    try:
        td = env.reset()
        plan = model.generate(td["pixels"][None], [env.task_text])
    finally:
        env.close()
    (episode, frame), = model.last_match
    demo = demos[episode].frames
    assert plan.shape == (1, 7, 3, 32, 32) and plan.dtype == torch.uint8
    # a reset frame (the arm at home) matches the start of a demo, and the plan runs to that demo's success
    assert frame < len(demo) // 4
    assert torch.equal(plan[0, -1], demo[-1])
    # a demo's own frame is found exactly
    model.generate(demo[[len(demo) // 2]], [env.task_text])
    assert model.last_match == [(episode, len(demo) // 2)]


def test_exclude_leaves_out_an_episode_per_frame_and_distances_are_exact():
    episodes = [_layout_episode(c) for c in (0, 2, 12)]  # layouts 0 and 1 overlap by two columns
    model = NearestDemoVideoModel(episodes, num_frames=2, key_size=16)
    frames = torch.stack([episodes[1].frames[3], episodes[2].frames[5]])
    assert model.nearest(frames, "open the door") == [(1, 3), (2, 5)]
    # each frame's own demo left out: the same frame of the overlapping layout (other rows overlap less)
    assert model.nearest(frames, "open the door", exclude=[1, -1]) == [(0, 3), (2, 5)]
    # a one-level difference is found: no cancellation error in the squared distances
    near = episodes[1].frames[[3]].clone()
    near[0, 0, 0, 0] = 1
    assert model.nearest(near, "open the door") == [(1, 3)]
    with pytest.raises(ValueError, match="exclude has 1 episode indices for 2 frames"):
        model.nearest(frames, "open the door", exclude=[1])
    single = NearestDemoVideoModel(episodes[:1])
    with pytest.raises(ValueError, match="no demo of task 'open the door' is left to match"):
        single.nearest(frames[:1], "open the door", exclude=[0])
