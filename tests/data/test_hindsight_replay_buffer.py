import math

import pytest
import torch
from tensordict import TensorDict

from torchrl_vg.data import HindsightReplayBuffer


def episode(uid, length, *, size=4, traj_id=None, done_at_end=True):
    """Steps of one episode whose frames and actions encode (uid, t): pixel[0] = t, pixel[1] = uid."""
    t = torch.arange(length + 1)
    frames = torch.zeros(length + 1, 3, size, size, dtype=torch.uint8)
    frames[:, 0] = t.view(-1, 1, 1).to(torch.uint8)
    frames[:, 1] = uid
    done = torch.zeros(length, 1, dtype=torch.bool)
    done[-1] = done_at_end
    td = TensorDict(
        {
            "pixels": frames[:-1],
            "action": torch.stack([t[:-1].float(), torch.full((length,), float(uid))], -1),
            ("next", "pixels"): frames[1:],
            ("next", "done"): done,
        },
        [length],
    )
    if traj_id is not None:
        td["collector", "traj_ids"] = torch.full((length,), traj_id)
    return td


def check_relabel(batch, horizon):
    t0 = batch["pixels"][:, 0, 0, 0].long()
    uid = batch["pixels"][:, 1, 0, 0].long()
    assert torch.equal(batch["goal_pixels"][:, 0, 0, 0].long(), t0 + horizon)
    assert torch.equal(batch["goal_pixels"][:, 1, 0, 0].long(), uid)  # same episode
    expected_t = t0.view(-1, 1) + torch.arange(horizon)
    assert torch.equal(batch["action_chunk"][..., 0].long(), expected_t)
    assert torch.equal(batch["action_chunk"][..., 1].long(), uid.view(-1, 1).expand(-1, horizon))
    return uid


def test_goal_is_exactly_h_later_in_the_same_episode():
    rb = HindsightReplayBuffer(10, horizon=5, batch_size=256, max_episode_steps=30, seed=0)
    for uid, length in enumerate([12, 30, 6, 20]):
        assert rb.extend(episode(uid, length), task="task-a") == 1
    batch = rb.sample()
    assert batch["pixels"].dtype == torch.uint8 and batch["action_chunk"].shape == (256, 5, 2)
    uid = check_relabel(batch, 5)
    assert set(uid.tolist()) == {0, 1, 2, 3}
    assert (batch["task_id"] == 0).all() and rb.tasks == ["task-a"]


@pytest.mark.parametrize("with_traj_ids", [True, False])
def test_slices_never_cross_episodes_when_split_across_extend_calls(with_traj_ids):
    torch.manual_seed(0)
    lengths = [17, 9, 25, 13, 30, 11]
    stream = torch.cat([episode(uid, n, traj_id=uid if with_traj_ids else None) for uid, n in enumerate(lengths)])
    rb = HindsightReplayBuffer(10, horizon=4, batch_size=512, max_episode_steps=30, seed=1)
    cuts = sorted(torch.randperm(stream.shape[0] - 1)[:7].add(1).tolist())
    added = 0
    for a, b in zip([0] + cuts, cuts + [stream.shape[0]]):
        added += rb.extend(stream[a:b])
    assert added == len(lengths) and rb.stats()["staged_steps"] == 0
    assert [e[2] for e in rb.pools["all"].episodes] == [n + 1 for n in lengths]
    check_relabel(rb.sample(), 4)


def test_batched_rows_from_two_envs():
    a, b = episode(0, 10), episode(1, 10)
    rb = HindsightReplayBuffer(4, horizon=3, batch_size=128, max_episode_steps=10, seed=0)
    assert rb.extend(torch.stack([a, b])) == 2
    assert set(check_relabel(rb.sample(), 3).tolist()) == {0, 1}


def test_fifo_evicts_oldest_whole_episodes():
    rb = HindsightReplayBuffer(3, horizon=2, batch_size=512, max_episode_steps=12, seed=0)
    for uid, length in enumerate([12, 5, 12, 7, 12, 3, 9]):
        rb.extend(episode(uid, length))
    assert [e[0] for e in rb.pools["all"].episodes] == [4, 5, 6]
    assert rb.stats()["pools"]["all"]["evicted_episodes"] == 4
    uid = check_relabel(rb.sample(), 2)
    assert set(uid.tolist()) == {4, 5, 6}


def test_short_episodes_are_counted_but_never_sampled(caplog):
    rb = HindsightReplayBuffer(5, horizon=6, batch_size=200, max_episode_steps=20, seed=0)
    with caplog.at_level("WARNING", logger="torchrl_vg.data.hindsight_replay_buffer"):
        rb.extend(episode(0, 5))  # 6 frames < horizon + 1
        rb.extend(episode(2, 5))
    assert [r.getMessage() for r in caplog.records].count(
        "an episode of 5 steps is shorter than horizon=6: it is stored but never sampled (warned once)") == 1
    with pytest.raises(RuntimeError, match="horizon \\+ 1 = 7 frames"):
        rb.sample()
    rb.extend(episode(1, 6))  # 7 frames: exactly one slice
    stats = rb.stats()["pools"]["all"]
    assert stats["episodes"] == 3 and stats["too_short_episodes"] == 2 and stats["sampleable_episodes"] == 1
    batch = rb.sample()
    assert (batch["pixels"][:, 1, 0, 0] == 1).all() and (batch["pixels"][:, 0, 0, 0] == 0).all()


def test_random_fraction_matches_within_binomial_tolerance():
    rb = HindsightReplayBuffer({"random": 4, "video": 2}, horizon=3, batch_size=64, random_fraction=0.3, max_episode_steps=10, seed=0)
    rb.extend(episode(0, 10), source="random")
    rb.extend(episode(1, 10), source="video")
    n, draws = 0, 200
    for _ in range(draws):
        batch = rb.sample()
        uid = check_relabel(batch, 3)
        assert torch.equal(batch["from_random_pool"], uid == 0)
        n += int(batch["from_random_pool"].sum())
    total = draws * 64
    sd = math.sqrt(total * 0.3 * 0.7)
    assert abs(n - 0.3 * total) < 4 * sd, (n / total)
    stats = rb.stats()["pools"]
    assert stats["random"]["episodes"] == 1 and stats["video"]["episodes"] == 1


def test_pools_take_their_own_episode_lengths():
    rb = HindsightReplayBuffer({"random": 2, "video": 2}, horizon=3, batch_size=32, random_fraction=0.5,
                               max_episode_steps={"random": 10, "video": 25}, seed=0)
    assert rb.max_episode_steps == {"random": 10, "video": 25}
    rb.extend(episode(0, 25), source="video")  # a whole plan, longer than a random episode
    with pytest.raises(ValueError, match="longer than max_episode_steps=10 of the 'random' pool"):
        rb.extend(episode(1, 25), source="random")
    assert rb.pools["random"].capacity_frames == 3 * 11 and rb.pools["video"].capacity_frames == 3 * 26
    with pytest.raises(ValueError, match="must give one length per pool"):
        HindsightReplayBuffer(2, horizon=3, random_fraction=0.5, max_episode_steps={"random": 10})


def test_empty_pool_lets_the_other_serve_the_batch():
    rb = HindsightReplayBuffer(4, horizon=3, batch_size=32, random_fraction=0.3, max_episode_steps=10, seed=0)
    rb.extend(episode(0, 10), source="random")
    assert rb.sample()["from_random_pool"].all()
    with pytest.raises(ValueError, match="pass source='random' or 'video'"):
        rb.extend(episode(1, 10))


def test_state_dict_round_trip_resumes_identically(tmp_path):
    make = lambda: HindsightReplayBuffer(3, horizon=3, batch_size=16, max_episode_steps=12, seed=0)  # noqa: E731
    rb = make()
    for uid in range(4):
        rb.extend(episode(uid, 12), task=f"t{uid % 2}")
    rb.extend(episode(9, 12, done_at_end=False)[:5])  # a staged, unfinished episode
    rb.dumps(tmp_path)
    restored = make()
    restored.loads(tmp_path)
    assert restored.stats() == rb.stats() and restored.tasks == rb.tasks
    for _ in range(3):
        a, b = rb.sample(), restored.sample()
        assert (a == b).all()
    # the staged part completes after the restore
    rest = episode(9, 12)[5:]
    assert restored.extend(rest) == 1 and rb.extend(rest) == 1
    assert (rb.sample() == restored.sample()).all()


def test_corrupt_checkpoint_is_named(tmp_path):
    (tmp_path / "replay_buffer.pt").write_bytes(b"garbage")
    rb = HindsightReplayBuffer(3, horizon=3, max_episode_steps=12)
    with pytest.raises(ValueError, match="replay_buffer.pt is not a readable replay buffer checkpoint"):
        rb.loads(tmp_path)


def test_memmap_storage_keeps_frames_on_disk(tmp_path):
    rb = HindsightReplayBuffer(3, horizon=3, batch_size=64, storage="memmap", path=tmp_path, max_episode_steps=12, seed=0)
    for uid in range(4):
        rb.extend(episode(uid, 12, size=16))
    assert any(p.suffix == ".memmap" for p in tmp_path.rglob("*")) or any(tmp_path.rglob("*pixels*"))
    assert set(check_relabel(rb.sample(), 3).tolist()) == {1, 2, 3}


def test_bytes_per_frame_are_uint8_images():
    rb = HindsightReplayBuffer(20, horizon=4, max_episode_steps=30)
    rb.extend(episode(0, 30, size=64))
    stats = rb.stats()["pools"]["all"]
    assert 3 * 64 * 64 <= stats["bytes_per_frame"] <= 1.05 * 3 * 64 * 64
    assert stats["bytes"] == stats["bytes_per_frame"] * stats["capacity_frames"]


def test_bad_input_is_named():
    rb = HindsightReplayBuffer(3, horizon=3, max_episode_steps=10)
    bad = episode(0, 10)
    bad["pixels"] = bad["pixels"].float()
    bad["next", "pixels"] = bad["next", "pixels"].float()
    with pytest.raises(TypeError, match="pixels must be uint8"):
        rb.extend(bad)
    with pytest.raises(ValueError, match="11 steps is longer than max_episode_steps=10"):
        rb.extend(episode(0, 11))
    with pytest.raises(ValueError, match="needs .action."):
        rb.extend(episode(0, 5).exclude("action"))
    with pytest.raises(ValueError, match="capacity_episodes for pool 'all' is 0"):
        HindsightReplayBuffer(0)
    with pytest.raises(ValueError, match="random_fraction=1.5"):
        HindsightReplayBuffer(3, random_fraction=1.5)
    rb.extend(episode(0, 10))
    with pytest.raises(ValueError, match="does not match the buffer's frames"):
        rb.extend(episode(1, 10, size=8))


@pytest.mark.metaworld
def test_real_metaworld_steps_from_a_collector():
    from torchrl.collectors import Collector
    from torchrl.envs import InitTracker, TransformedEnv

    from torchrl_vg.envs import make_metaworld_env
    from torchrl_vg.exploration import ChunkedRandomPolicy

    env = TransformedEnv(make_metaworld_env("door-open", image_size=32, max_episode_steps=25, seed=0), InitTracker())
    policy = ChunkedRandomPolicy(env.action_spec, chunk_len=8, gripper_dims=(3,), seed=0)
    collector = Collector(env, policy, frames_per_batch=20, total_frames=100, auto_register_policy_transforms=False)
    rb = HindsightReplayBuffer(10, horizon=4, batch_size=32, max_episode_steps=25, seed=0)
    collected = []
    for batch in collector:
        collected.append(batch.clone())
        rb.extend(batch, task=env.task_text)
    collector.shutdown()
    steps = torch.cat(collected)
    assert len(rb) == 4 and rb.stats()["frames"] == 4 * 26
    # each episode's observations: its steps' pixels, then the last step's next pixels
    ids = steps["collector", "traj_ids"]
    episodes = [
        (torch.cat([steps["pixels"][ids == i], steps["next", "pixels"][ids == i][-1:]]), steps["action"][ids == i])
        for i in ids.unique()
    ]
    sample = rb.sample()
    for i in range(sample.shape[0]):
        hits = [
            (frames, actions, int(t))
            for frames, actions in episodes
            for t in (frames == sample["pixels"][i]).flatten(1).all(1).nonzero().flatten()
        ]
        assert len(hits) == 1  # the start frame is found once, in one episode
        frames, actions, t = hits[0]
        assert torch.equal(frames[t + 4], sample["goal_pixels"][i])
        assert torch.allclose(actions[t : t + 4], sample["action_chunk"][i])
    assert rb.tasks == ["open the door"]


def test_built_from_torchrl_parts_with_one_generator(tmp_path):
    from torchrl.data import ReplayBufferEnsemble, SliceSampler, Writer

    rb = HindsightReplayBuffer({"random": 2, "video": 2}, horizon=3, batch_size=8, random_fraction=0.5, max_episode_steps=10, seed=0)
    assert isinstance(rb.replay, ReplayBufferEnsemble) and all(isinstance(w, Writer) for w in rb.pools.values())
    rb.extend(episode(0, 10), source="random")
    rb.dumps(tmp_path)
    for buffer in (rb, HindsightReplayBuffer({"random": 2, "video": 2}, horizon=3, batch_size=8, random_fraction=0.5, max_episode_steps=10)):
        buffer.loads(tmp_path)  # loads sets a new generator on every part
        samplers = [member.sampler for member in buffer.replay._rbs]
        assert all(isinstance(s, SliceSampler) and s._rng is buffer.generator for s in samplers)
    assert (rb.sample() == buffer.sample()).all()


def test_state_dict_round_trip_with_an_empty_pool(tmp_path):
    make = lambda: HindsightReplayBuffer({"random": 2, "video": 3}, horizon=3, batch_size=16, random_fraction=0.3,  # noqa: E731
                                         max_episode_steps=10, seed=0)
    rb = make()
    rb.extend(episode(0, 10), source="random")  # the video pool stays empty
    torch.save(rb.state_dict(), tmp_path / "state.pt")
    restored = make()
    restored.load_state_dict(torch.load(tmp_path / "state.pt", weights_only=True))
    assert restored.stats() == rb.stats() and (restored.sample() == rb.sample()).all()
    for buffer in (rb, restored):
        buffer.extend(episode(1, 10), source="video")
    a, b = rb.sample(), restored.sample()
    assert (a == b).all() and set(check_relabel(a, 3).tolist()) == {0, 1}


def test_loaded_memmap_buffer_does_not_read_the_checkpoint_files(tmp_path):
    import shutil

    rb = HindsightReplayBuffer(3, horizon=3, batch_size=32, storage="memmap", path=tmp_path / "live", max_episode_steps=12, seed=0)
    for uid in range(4):
        rb.extend(episode(uid, 12, size=8))
    rb.dumps(tmp_path / "checkpoint")
    restored = HindsightReplayBuffer(3, horizon=3, batch_size=32, storage="memmap", path=tmp_path / "restored", max_episode_steps=12, seed=0)
    restored.loads(tmp_path / "checkpoint")
    shutil.rmtree(tmp_path / "checkpoint")  # the trainer deletes an older checkpoint once a newer one is written
    a, b = rb.sample(), restored.sample()
    assert (a == b).all() and set(check_relabel(b, 3).tolist()) == {1, 2, 3}
    assert [e[0] for e in restored.pools["all"].episodes] == [1, 2, 3]


def test_checkpoint_errors_name_the_problem(tmp_path):
    old = tmp_path / "old"
    old.mkdir()
    # the single-file layout of torchrl_vg before the buffer was built from TorchRL parts
    torch.save({"pools": {"all": {}}, "staged": [], "tasks": [], "next_uid": 0, "generator": torch.Generator().get_state(),
                "shapes": {"image": [], "action_dim": 0}}, old / "replay_buffer.pt")
    rb = HindsightReplayBuffer(3, horizon=3, max_episode_steps=12)
    with pytest.raises(ValueError, match=r"replay_buffer.pt is a replay buffer of an older torchrl_vg .*start the run afresh") as err:
        rb.loads(old)
    assert "\n" not in str(err.value)
    with pytest.raises(FileNotFoundError, match="no replay buffer at"):
        rb.loads(tmp_path / "nowhere")
    rb.extend(episode(0, 12))
    rb.dumps(tmp_path / "new")
    with pytest.raises(ValueError, match=r"holds pools of .*\{'all': \[3, 13\]\}, this buffer \{'all': \[4, 13\]\}"):
        HindsightReplayBuffer(4, horizon=3, max_episode_steps=12).loads(tmp_path / "new")
    with pytest.raises(ValueError, match=r"has pools \['all'\], this buffer has \['random', 'video'\]"):
        HindsightReplayBuffer(3, horizon=3, random_fraction=0.3, max_episode_steps=12).loads(tmp_path / "new")
    (tmp_path / "new" / "pools" / "writer" / "0" / "episodes.json").unlink()
    with pytest.raises(ValueError, match="pools is not a readable replay buffer checkpoint .*folder whole"):
        HindsightReplayBuffer(3, horizon=3, max_episode_steps=12).loads(tmp_path / "new")
