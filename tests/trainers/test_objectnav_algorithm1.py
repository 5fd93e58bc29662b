"""Algorithm 1 on the discrete object-navigation env: discrete random exploration, oracle plans, MLP updates."""

import pytest
import torch
from torchrl.data import Categorical

from torchrl_vg.collectors import VideoGuidedCollector
from torchrl_vg.data import HindsightReplayBuffer
from torchrl_vg.experiment.policy import make_policy
from torchrl_vg.exploration import DiscreteChunkedRandomPolicy
from torchrl_vg.modules import GoalConditionedMLPActor

pytest.importorskip("miniworld")

from torchrl_vg.envs.objectnav import DONE, ObjectNavOracle, make_objectnav_envs  # noqa: E402  (needs miniworld)

STEPS, SIZE = 10, 32


def build(tmp_path, tasks=2):
    torch.manual_seed(0)
    makers = dict(list(make_objectnav_envs("studio", image_size=SIZE, max_episode_steps=STEPS, sim_state=True).items())[:tasks])
    policy = make_policy(Categorical(4), kind="mlp", preset="nav_small", image_size=SIZE)
    buffer = HindsightReplayBuffer({"random": 20, "video": 10}, horizon=1, batch_size=8, random_fraction=0.3, max_episode_steps=STEPS, seed=0)
    collector = VideoGuidedCollector(
        makers, ObjectNavOracle(image_size=SIZE, max_steps=30), policy.env_policy, buffer, episode_steps=STEPS,
        n_random_init=4, n_random_extra=1, random_every=2, video_every=1, steps_per_subgoal=2, seed=0,
        random_policy=DiscreteChunkedRandomPolicy, random_policy_kwargs={"chunk_len": 1},  # the paper: uniform over the 4 actions
    )
    from torchrl_vg.trainers import VideoGuidedTrainer

    trainer = VideoGuidedTrainer(policy.loss, collector, buffer, policy.ema, env_policy=policy.env_policy, warm_start_steps=2,
                                 iterations=2, out_dir=tmp_path, progress=False, log_every=1)
    return trainer


def test_algorithm1_runs_on_discrete_navigation(tmp_path):
    trainer = build(tmp_path)
    collector, buffer = trainer.collector, trainer.buffer
    assert all(isinstance(p, DiscreteChunkedRandomPolicy) for p in collector.random_policies.values())
    before = [p.detach().clone() for p in trainer.actor.parameters()]
    trainer.train()
    assert trainer.step == 4 and trainer.iteration == 2  # 2 warm-start updates, then 2 iterations
    assert any(not torch.equal(a, p) for a, p in zip(before, trainer.actor.parameters()))
    pools = buffer.stats()["pools"]
    # per task: 4 initial + 1 extra (iteration 2) random episodes; 1 video-guided at iterations 1 and 2
    assert pools["random"]["episodes"] == 2 * 5 and pools["video"]["episodes"] == 2 * 2
    for task, row in collector.summary().items():
        assert row["random_episodes"] == 5 and row["video_episodes"] == 2, task
    # episodes end at a success or at the step limit: no episode is longer than STEPS steps, and a 'done' away from the
    # target is a wasted step, not the end, so uniform random actions (a quarter of them done) still run to the limit
    for name in ("random", "video"):
        frames = [e[2] for e in buffer.pools[name].episodes]
        assert all(2 <= f <= STEPS + 1 for f in frames), (name, frames)
    assert sum(e[2] == STEPS + 1 for e in buffer.pools["random"].episodes) >= 8
    random_actions = buffer.pools["random"].index[:]["action"].reshape(-1)
    assert set(random_actions.long().tolist()) <= {0, 1, 2, DONE} and (random_actions == DONE).any()
    sample = buffer.sample()
    assert sample["action_chunk"].shape == (8, 1, 1) and sample["from_random_pool"].any() and (~sample["from_random_pool"]).any()
    collector.shutdown()


def test_navigation_preset_and_unchanged_defaults():
    policy = make_policy(Categorical(4), kind="mlp", preset="nav", image_size=SIZE)
    linears = [(m.in_features, m.out_features) for m in policy.actor.mlp if isinstance(m, torch.nn.Linear)]
    assert linears == [(1024, 256), (256, 128), (128, 4)]  # the paper's iTHOR table
    assert policy.actor.encoder.trunk[0].kernel_size == (7, 7)  # ResNet18's stem
    # today's default MLP (two hidden layers of hidden_dim) is the same network, weight for weight
    torch.manual_seed(0)
    default = GoalConditionedMLPActor(Categorical(4), image_size=SIZE, discrete=True, encoder="small")
    torch.manual_seed(0)
    explicit = GoalConditionedMLPActor(Categorical(4), image_size=SIZE, discrete=True, encoder="small", hidden_dims=(256, 256))
    assert default.state_dict().keys() == explicit.state_dict().keys()
    assert all(torch.equal(v, explicit.state_dict()[k]) for k, v in default.state_dict().items())
    with pytest.raises(ValueError, match="hidden_dims=\\(\\) must be one or more positive ints"):
        GoalConditionedMLPActor(Categorical(4), image_size=SIZE, discrete=True, encoder="small", hidden_dims=())
    with pytest.raises(ValueError, match="policy.preset='nav' is unknown for policy.kind=diffusion"):
        make_policy(Categorical(4), kind="diffusion", preset="nav", image_size=SIZE)


def test_random_policy_must_be_a_factory():
    makers = dict(list(make_objectnav_envs("studio", image_size=SIZE, max_episode_steps=STEPS).items())[:1])
    buffer = HindsightReplayBuffer({"random": 2, "video": 2}, horizon=1, random_fraction=0.3, max_episode_steps=STEPS)
    with pytest.raises(TypeError, match="random_policy=.* must build a policy"):
        VideoGuidedCollector(makers, ObjectNavOracle(image_size=SIZE), None, buffer, episode_steps=STEPS, random_policy="discrete")
    # the continuous default refuses the discrete spec, naming the fix
    with pytest.raises(TypeError, match="discrete actions need a discrete random policy"):
        VideoGuidedCollector(makers, ObjectNavOracle(image_size=SIZE), None, buffer, episode_steps=STEPS)
