import functools

import pytest
import torch
from tensordict.nn import TensorDictModule
from torch import nn

from torchrl_vg.collectors import VideoGuidedCollector
from torchrl_vg.data import HindsightReplayBuffer
from torchrl_vg.envs import make_metaworld_env
from torchrl_vg.video import VideoModel

pytestmark = pytest.mark.metaworld


class StillModel(VideoModel):
    num_frames = 2

    def generate(self, pixels, tasks, *, num_frames=None, generator=None):
        self.check_inputs(pixels, tasks)
        return pixels.unsqueeze(1).expand(-1, num_frames or self.num_frames, -1, -1, -1).clone()


class GoalDifference(nn.Module):
    """A stand-in goal-conditioned policy: moves by the mean colour difference to the goal."""

    def forward(self, pixels, goal):
        d = (goal.float() - pixels.float()).mean(dim=(-1, -2, -3), keepdim=False)
        return torch.stack([d, d, d, d], -1).clamp(-1, 1)


def make_collector(tasks, **kwargs):
    make = {text: functools.partial(make_metaworld_env, name, image_size=16, max_episode_steps=10) for name, text in tasks}
    buffer = HindsightReplayBuffer({"random": 50, "video": 50}, horizon=4, batch_size=64, random_fraction=0.3, max_episode_steps=10, seed=0)
    policy = TensorDictModule(GoalDifference(), in_keys=["pixels", "goal_pixels"], out_keys=["action"])
    collector = VideoGuidedCollector(
        make, StillModel(), policy, buffer, episode_steps=10, n_random_init=3, n_random_extra=2,
        random_every=4, video_every=2, steps_per_subgoal=3, random_policy_kwargs={"chunk_len": 4, "gripper_dims": (3,)}, **kwargs,
    )
    return collector, buffer


def test_schedule_counts_and_source_tags():
    collector, buffer = make_collector([("door-open-v3", "open the door")])
    collector.bootstrap()
    assert buffer.stats()["pools"]["random"]["episodes"] == 3 and buffer.stats()["pools"]["video"]["episodes"] == 0
    counts = [collector.step(i) for i in range(1, 9)]
    # video every 2 iterations (2, 4, 6, 8), 2 more random every 4 (4, 8)
    assert sum(c["video"] for c in counts) == 4 and sum(c["random"] for c in counts) == 4
    stats = buffer.stats()["pools"]
    assert stats["random"]["episodes"] == 7 and stats["video"]["episodes"] == 4
    assert stats["video"]["frames"] == 4 * 11
    summary = collector.summary()["open the door"]
    assert summary["video_episodes"] == 4 and summary["random_episodes"] == 7 and summary["video_frames"] == 40
    batch = buffer.sample()
    assert batch["from_random_pool"].any() and (~batch["from_random_pool"]).any()
    assert [i for i, _ in collector.stats["open the door"]["video"].history] == [2, 4, 6, 8]
    collector.shutdown()


def test_multi_task_shares_one_buffer():
    collector, buffer = make_collector([("door-open-v3", "open the door"), ("handle-press-v3", "press the handle down")])
    collector.bootstrap()
    collector.step(2)
    assert buffer.tasks == ["open the door", "press the handle down"]
    assert set(buffer.sample(256)["task_id"].tolist()) == {0, 1}
    state = collector.state_dict()
    again, _ = make_collector([("door-open-v3", "open the door"), ("handle-press-v3", "press the handle down")])
    again.load_state_dict(state)
    assert again.summary() == collector.summary() and again.iteration == 2
    collector.shutdown()
    again.shutdown()


def test_buffer_without_pools_is_refused():
    with pytest.raises(ValueError, match="random_fraction=0.3"):
        VideoGuidedCollector({}, StillModel(), None, HindsightReplayBuffer(5, horizon=4, max_episode_steps=10))
    pools = HindsightReplayBuffer({"random": 5, "video": 5}, horizon=4, random_fraction=0.3, max_episode_steps=10)
    with pytest.raises(ValueError, match=r"n_random_init=-5 must be an int >= 0"):
        VideoGuidedCollector({}, StillModel(), None, pools, n_random_init=-5)


def test_video_episodes_follow_the_whole_plan():
    tasks = {"open the door": functools.partial(make_metaworld_env, "door-open-v3", image_size=16, max_episode_steps=10)}
    long = {"open the door": functools.partial(make_metaworld_env, "door-open-v3", image_size=16, max_episode_steps=14)}
    buffer = HindsightReplayBuffer({"random": 5, "video": 5}, horizon=4, batch_size=8, random_fraction=0.3,
                                   max_episode_steps={"random": 10, "video": 14}, seed=0)
    policy = TensorDictModule(GoalDifference(), in_keys=["pixels", "goal_pixels"], out_keys=["action"])
    with pytest.raises(ValueError, match="pass make_video_envs, env factories with max_episode_steps=14"):
        VideoGuidedCollector(tasks, StillModel(), policy, buffer, episode_steps=10, video_episode_steps=14)
    collector = VideoGuidedCollector(tasks, StillModel(), policy, buffer, make_video_envs=long, episode_steps=10, video_episode_steps=14,
                                     n_random_init=1, video_every=1, n_random_extra=0, steps_per_subgoal=7)
    collector.bootstrap(progress=False)
    collector.step(1)
    stats = buffer.stats()["pools"]
    assert stats["random"]["frames"] == 11 and stats["video"]["frames"] == 15  # 2 plan frames x 7 steps
    collector.shutdown()


class CountingNegative(VideoModel):
    """Plans the start frame's negative (unlike a reset frame copied as a placeholder) and counts its plans."""

    num_frames = 2

    def __init__(self):
        self.calls = 0

    def generate(self, pixels, tasks, *, num_frames=None, generator=None):
        self.check_inputs(pixels, tasks)
        self.calls += 1
        return (255 - pixels).unsqueeze(1).expand(-1, num_frames or self.num_frames, -1, -1, -1).clone()


def test_a_video_episode_samples_the_video_model_only_for_the_steps_it_keeps():
    model = CountingNegative()
    buffer = _Episodes()
    make = {"open the door": functools.partial(make_metaworld_env, "door-open-v3", image_size=16, max_episode_steps=10)}
    policy = TensorDictModule(GoalDifference(), in_keys=["pixels", "goal_pixels"], out_keys=["action"])
    collector = VideoGuidedCollector(make, model, policy, buffer, episode_steps=10, n_random_init=0, video_every=1, n_random_extra=0,
                                     steps_per_subgoal=3)
    transform = collector.transforms["open the door"]
    assert model.calls == 0  # nothing is reset or planned before the first episode
    for i in (1, 2):
        before = model.calls
        collector.step(i)
        # the reset's plan and the replan once its 2 frames x 3 steps are spent; no reset after the last step
        assert model.calls - before == 2 and transform.planned_resets == 0
        _, episode = buffer.episodes[-1]
        assert episode.batch_size == torch.Size([10])
        assert torch.equal(episode["goal_pixels"][0], 255 - episode["pixels"][0])  # a real plan, not a placeholder
        assert torch.equal(episode["goal_pixels"][6], 255 - episode["pixels"][6])  # the replan's, from step 6's frame
    collector.shutdown()


class _Episodes:
    """A stand-in buffer that keeps the episodes it is given, in order."""

    random_fraction = 0.3

    def __init__(self):
        self.episodes = []

    def extend(self, tensordict, *, source=None, task=None):
        self.episodes.append((source, tensordict.clone()))
        return 1


def _random_run(num_workers, n_episodes):
    make = {"open the door": functools.partial(make_metaworld_env, "door-open-v3", image_size=16, max_episode_steps=6)}
    inbox = _Episodes()
    policy = TensorDictModule(GoalDifference(), in_keys=["pixels", "goal_pixels"], out_keys=["action"])
    collector = VideoGuidedCollector(make, StillModel(), policy, inbox, episode_steps=6, n_random_init=n_episodes,
                                     random_policy_kwargs={"chunk_len": 2, "sigma": 0.3, "gripper_dims": (3,)}, seed=3, num_workers=num_workers)
    collector.bootstrap(progress=False)
    collector.shutdown()
    return collector, inbox.episodes


def test_random_episodes_are_the_same_whatever_the_worker_count():
    """3 episodes on 2 worker processes (a batch of two, then one): the buffer gets the same whole episodes, in order,
    as in one process. (A killed worker: tests/collectors/test_episode_workers.py.)"""
    one, serial = _random_run(1, 3)
    two, parallel = _random_run(2, 3)
    assert two.num_workers == 2 and one.num_workers == 1 and two.workers is None  # shut down
    assert len(serial) == len(parallel) == 3
    for (_, a), (_, b) in zip(serial, parallel):
        assert a.shape == b.shape == torch.Size([6])
        assert torch.equal(a["pixels"], b["pixels"]) and torch.equal(a["action"], b["action"])
        assert torch.equal(a["next", "pixels"], b["next", "pixels"])
    assert not torch.equal(serial[0][1]["action"], serial[1][1]["action"])  # episodes differ from each other
    assert two.stats["open the door"]["random"].episodes == 3 and two.stats["open the door"]["random"].frames == 18


def test_an_episode_depends_on_its_index_alone_and_leaves_the_learners_rng_alone():
    collector, _ = make_collector([("door-open-v3", "open the door")])
    first = collector.collect_episode("open the door", "video", 5)
    collector.collect_episode("open the door", "random", 0)  # other episodes in between change nothing
    torch.manual_seed(0)
    expected = torch.rand(3)
    torch.manual_seed(0)
    again = collector.collect_episode("open the door", "video", 5)
    assert torch.equal(torch.rand(3), expected)  # the episode's own noise came from a forked stream
    assert torch.equal(first["pixels"], again["pixels"]) and torch.equal(first["action"], again["action"])
    with pytest.raises(ValueError, match="not one of this collector's tasks"):
        collector.collect_episode("close the door", "video", 0)
    collector.shutdown()


def test_a_random_policy_without_seed_envs_is_refused():
    class Unseeded(TensorDictModule):
        pass

    def factory(spec, *, seed, **kwargs):
        return Unseeded(nn.Identity(), in_keys=["is_init"], out_keys=["action"])

    with pytest.raises(TypeError, match="has no seed_envs"):
        make_collector([("door-open-v3", "open the door")], random_policy=factory)


class ScaledGoalDifference(GoalDifference):
    """GoalDifference with a weight, so that a worker acting with stale weights would act otherwise."""

    def __init__(self):
        super().__init__()
        self.scale = nn.Parameter(torch.tensor(1.0))

    def forward(self, pixels, goal):
        return (self.scale * super().forward(pixels, goal)).clamp(-1, 1)


def test_a_multi_task_runs_video_episodes_on_the_workers_with_the_weights_of_now():
    """Two tasks, 2 workers: each round of video-guided episodes (one per task) runs on the workers with the policy's
    weights written at that moment, and the buffer gets what one process collects, in the same order."""
    make = {text: functools.partial(make_metaworld_env, name, image_size=16, max_episode_steps=6)
            for name, text in (("door-open-v3", "open the door"), ("drawer-open-v3", "open the drawer"))}
    runs = {}
    for workers in (1, 2):
        inbox = _Episodes()
        policy = TensorDictModule(ScaledGoalDifference(), in_keys=["pixels", "goal_pixels"], out_keys=["action"])
        collector = VideoGuidedCollector(make, StillModel(), policy, inbox, episode_steps=6, n_random_init=1, video_every=1,
                                         random_policy_kwargs={"chunk_len": 2, "gripper_dims": (3,)}, seed=5, num_workers=workers)
        try:
            collector.collect("video")
            with torch.no_grad():
                policy.module.scale.fill_(-3.0)  # a learner's update between two rounds
            collector.step(1)
        finally:
            collector.shutdown()
        runs[workers] = [ep for source, ep in inbox.episodes if source == "video"]
    assert len(runs[1]) == len(runs[2]) == 4
    for a, b in zip(runs[1], runs[2]):
        assert torch.equal(a["action"], b["action"]) and torch.equal(a["next", "pixels"], b["next", "pixels"])
    assert not torch.equal(runs[1][0]["action"].sign(), runs[1][2]["action"].sign())  # the new weights act otherwise


def test_shutdown_frees_the_envs_and_keeps_the_summary_and_state():
    import gc
    import weakref

    from torchrl_vg.envs.pixel_env import find_pixel_wrapper

    collector, _ = make_collector([("door-open-v3", "open the door")])
    collector.bootstrap(progress=False)
    collector.step(2)
    envs = [weakref.ref(find_pixel_wrapper(env)) for env in collector._envs.values()]
    assert all(ref() is not None for ref in envs)
    state, summary = collector.state_dict(), collector.summary()
    collector.shutdown()
    gc.collect()
    # nothing holds the envs any more: their simulators and renderers are freed (LIBERO's: over a GB each)
    assert all(ref() is None for ref in envs)
    assert collector.summary() == summary and collector.state_dict()["stats"] == state["stats"]
    with pytest.raises(RuntimeError, match="collector is shut down"):
        collector.step(4)
    collector.shutdown()  # twice is fine


def test_shutdown_frees_the_envs_in_a_fresh_process_without_mujoco_gl():
    """As the examples start: MUJOCO_GL unset, so the first env's build chooses the GL context (and imports PyOpenGL,
    whose kept ImportError had held the frames of that moment, the collector's envs among them)."""
    import os
    import subprocess
    import sys

    script = """
import gc, weakref
from tests.collectors.test_video_guided_collector import make_collector
from torchrl_vg.envs.pixel_env import find_pixel_wrapper
collector, _ = make_collector([("door-open-v3", "open the door"), ("drawer-open-v3", "open the drawer")])
envs = [weakref.ref(find_pixel_wrapper(env)) for env in collector._envs.values()]
collector.shutdown()
gc.collect()
print(sum(ref() is not None for ref in envs), len(envs))
"""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, cwd=root, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split()[-2:] == ["0", "4"]  # none of the 4 envs alive


def test_an_episode_that_ends_early_takes_no_step_or_reset_after_its_end():
    """A rollout per episode: a TorchRL Collector filled its batch (8 steps here) and reset after it, for nothing."""
    from torchrl.envs import Transform

    from torchrl_vg.envs.objectnav import DONE, make_objectnav_env
    from torchrl_vg.exploration import DiscreteChunkedRandomPolicy

    class Count(Transform):  # counts on the class: TorchRL clones a transform when it wraps a transformed env
        steps = resets = 0

        def _step(self, tensordict, next_tensordict):
            type(self).steps += 1
            return next_tensordict

        def _reset(self, tensordict, tensordict_reset):
            type(self).resets += 1
            return tensordict_reset

    def make():  # `done` ends the episode at once: every random action below is `done`
        return make_objectnav_env("studio", "red box", image_size=16, max_episode_steps=8, done_ends_episode=True).append_transform(Count())

    inbox = _Episodes()
    policy = TensorDictModule(GoalDifference(), in_keys=["pixels", "goal_pixels"], out_keys=["action"])
    probs = [1.0 if a == DONE else 0.0 for a in range(4)]
    collector = VideoGuidedCollector({"go to the red box": make}, StillModel(), policy, inbox, episode_steps=8, n_random_init=3,
                                     video_every=0, random_policy=DiscreteChunkedRandomPolicy,
                                     random_policy_kwargs={"chunk_len": 1, "probs": probs})
    collector.bootstrap(progress=False)
    assert [episode.batch_size for _, episode in inbox.episodes] == [torch.Size([1])] * 3
    assert all(int(episode["action"].reshape(-1)[0]) == DONE for _, episode in inbox.episodes)
    assert (Count.steps, Count.resets) == (3, 3)  # one step and one seeded reset per episode, in both envs together
    collector.shutdown()
