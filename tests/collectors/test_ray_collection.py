import functools
import logging
import os
import sys

import pytest
import torch

ray = pytest.importorskip("ray")

from torchrl.envs import Transform  # noqa: E402

from torchrl_vg.collectors import RayVideoGuidedCollector, VideoGuidedCollector  # noqa: E402
from torchrl_vg.data import HindsightReplayBuffer  # noqa: E402
from torchrl_vg.envs import make_metaworld_env  # noqa: E402
from torchrl_vg.modules import ChunkedDiffusionActor  # noqa: E402
from torchrl_vg.video import OracleVideoModel  # noqa: E402

pytestmark = [pytest.mark.metaworld, pytest.mark.slow, pytest.mark.filterwarnings("ignore::FutureWarning")]
ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this test module

TASK = "open the door"
STEPS = 10
SCHEDULE = {"episode_steps": STEPS, "n_random_init": 4, "n_random_extra": 1, "random_every": 2, "video_every": 1, "steps_per_subgoal": 3,
            "random_policy_kwargs": {"chunk_len": 4}, "seed": 3}


class CrashMidEpisode(Transform):
    """Kills its worker process at an episode's 4th step once ``flag`` exists (the first worker there takes the flag)."""

    def __init__(self, flag):
        super().__init__()
        self.flag, self.steps = flag, 0

    def _reset(self, tensordict, tensordict_reset):
        self.steps = 0
        return tensordict_reset

    def _step(self, tensordict, next_tensordict):
        self.steps += 1
        if self.steps == 4 and os.path.exists(self.flag):
            try:
                os.remove(self.flag)
            except FileNotFoundError:  # another worker took it
                return next_tensordict
            os._exit(1)
        return next_tensordict


def door_open(flag):
    env = make_metaworld_env("door-open-v3", image_size=16, max_episode_steps=STEPS, sim_state=True, state="full")
    return env.append_transform(CrashMidEpisode(flag))


def make_parts(flag):
    make = functools.partial(door_open, str(flag))
    probe = make()
    actor = ChunkedDiffusionActor(probe.action_spec, image_size=16, horizon=4, n_action_steps=2, preset="small")
    probe.close()
    buffer = HindsightReplayBuffer({"random": 20, "video": 20}, horizon=4, batch_size=8, random_fraction=0.3, max_episode_steps=STEPS, seed=0)
    episodes = []  # (source, episode) as the buffer receives them
    extend = buffer.extend

    def recording_extend(td, *, source=None, task=None):
        episodes.append((source, td.clone()))
        return extend(td, source=source, task=task)

    buffer.extend = recording_extend
    return {TASK: make}, actor.as_multistep(), buffer, episodes


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def crash_flag(tmp_path_factory):
    return tmp_path_factory.mktemp("ray") / "crash"


@pytest.fixture(scope="module")
def on_ray(local_ray, crash_flag):
    make, policy, buffer, episodes = make_parts(crash_flag)
    collector = RayVideoGuidedCollector(make, OracleVideoModel(image_size=16), policy, buffer, num_workers=2, **SCHEDULE)
    yield collector, policy, buffer, episodes
    collector.shutdown()


def test_episodes_reach_the_buffer_with_in_process_layouts_and_pushed_weights(on_ray, crash_flag):
    collector, policy, buffer, episodes = on_ray
    collector.bootstrap(progress=False)
    with torch.no_grad():  # the learner's weights move (as the EMA does); video-guided episodes must act with them
        for p in policy.parameters():
            p.add_(0.01)
    assert collector.step(2) == {"random": 1, "video": 1}
    pools = buffer.stats()["pools"]
    assert (pools["random"]["episodes"], pools["video"]["episodes"]) == (5, 1)
    assert [s for s, _ in episodes] == ["random"] * 4 + ["video", "random"]  # request order, whatever worker finished first
    for _, ep in episodes:
        assert ep.batch_size == torch.Size([STEPS]) and ep["pixels"].dtype == torch.uint8 and bool(ep["next", "done"][-1])
    s = collector.summary()[TASK]
    assert (s["random_episodes"], s["video_episodes"], s["random_frames"]) == (5, 1, 5 * STEPS)

    learner = policy.state_dict()
    for version, state in ray.get([w.policy_state.remote() for w in collector.workers]):
        assert version == 1 and state.keys() == learner.keys()
        assert all(torch.equal(state[k], learner[k]) for k in learner)

    # the in-process collector's random episodes 0..4 start from the same layouts
    make, policy_1, buffer_1, episodes_1 = make_parts(crash_flag)
    local = VideoGuidedCollector(make, OracleVideoModel(image_size=16), policy_1, buffer_1, **SCHEDULE)
    local.bootstrap(progress=False)
    local.collect("random")
    local.shutdown()
    ray_random = [ep for s, ep in episodes if s == "random"]
    assert len(episodes_1) == len(ray_random) == 5
    for (_, mine), theirs in zip(episodes_1, ray_random):
        assert torch.equal(mine["pixels"][0], theirs["pixels"][0])
        assert torch.equal(mine["observation"][0], theirs["observation"][0])
    assert not torch.equal(ray_random[0]["observation"][0], ray_random[1]["observation"][0])  # layouts do differ per episode

    state = collector.state_dict()
    collector.load_state_dict(state)
    assert collector.state_dict() == state and state["iteration"] == 2


def test_dead_workers_are_replaced_and_their_episodes_requested_again(on_ray, crash_flag, caplog):
    collector, _, buffer, episodes = on_ray
    before, stored = collector.stats[TASK]["random"].episodes, len(episodes)
    killed = collector.workers[0]
    ray.kill(killed)  # one worker killed between episodes, one process dying in the middle of its episode
    crash_flag.touch()
    with caplog.at_level(logging.WARNING, logger="torchrl_vg.collectors.ray_collection"):
        collector.collect("random", 3)
    assert not crash_flag.exists() and caplog.text.count("died during") == collector.restarts == 2
    assert collector.workers[0] is not killed
    assert collector.stats[TASK]["random"].episodes == before + 3  # the schedule's count, no episode lost or doubled
    assert len(episodes) == stored + 3 and all(ep.batch_size == torch.Size([STEPS]) and bool(ep["next", "done"][-1]) for _, ep in episodes[stored:])
    collector.collect("video")  # the replacements get the weights and the run goes on
    assert {v for v, _ in ray.get([w.policy_state.remote() for w in collector.workers])} == {collector._weights_version}


def test_a_shut_down_collector_refuses_to_collect_and_keeps_its_counts(local_ray, crash_flag):
    make, policy, buffer, _ = make_parts(crash_flag)
    # worker_cpus=0: the module's collector still holds the local instance's 2 CPUs (a 1-CPU actor would wait for one forever)
    collector = RayVideoGuidedCollector(make, OracleVideoModel(image_size=16), policy, buffer, num_workers=1, worker_cpus=0, **SCHEDULE)
    collector.collect("random")
    collector.shutdown()
    assert collector.closed and collector.workers == []
    for mode in ("random", "video"):  # no worker left: it waited on an empty set before (video: after a ray.put)
        with pytest.raises(RuntimeError, match="shut down"):
            collector.collect(mode)
    assert collector.summary()[TASK]["random_episodes"] == 1 and collector.state_dict()["stats"][TASK]["random"][0] == 1


def test_the_config_keeps_ray_off_by_default():
    import torchrl_vg
    from pathlib import Path

    from torchrl_vg.experiment import load_run_config

    cfg = load_run_config(Path(torchrl_vg.__file__).parents[1] / "configs" / "metaworld_door_open.yaml", ["explore.ray_workers=4"])
    assert (cfg["explore"]["ray"], cfg["explore"]["ray_address"], cfg["explore"]["ray_workers"]) == (False, None, 4)
