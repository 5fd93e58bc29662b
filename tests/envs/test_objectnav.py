import numpy as np
import pytest
import torch
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.envs import InitTracker, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_vg.data import HindsightReplayBuffer
from torchrl_vg.envs.objectnav import (
    DONE,
    MOVE_AHEAD,
    SCENES,
    TURN_LEFT,
    ObjectNavExpert,
    make_objectnav_env,
    make_objectnav_envs,
    make_objectnav_gym_env,
    objectnav_tasks,
)
from torchrl_vg.exploration import DiscreteChunkedRandomPolicy
from torchrl_vg.modules import GoalConditionedMLPActor

pytest.importorskip("miniworld")


def test_contract_specs_and_tasks():
    assert len(objectnav_tasks()) == 12 and len(SCENES) == 4
    env = make_objectnav_env("apartment", "barrel", image_size=32, seed=0)
    check_env_specs(env)
    torch.manual_seed(0)  # the rollout's random actions come from torch's global generator
    td = env.rollout(5, break_when_any_done=False)
    assert td["pixels"].dtype == torch.uint8 and td["pixels"].shape == (5, 3, 32, 32)
    assert td["pixels"].float().std() > 5 and env.task_text == "go to the barrel"
    assert td["next", "success"].dtype == torch.bool and env.action_spec.space.n == 4
    env.close()


def test_done_succeeds_only_near_the_visible_target():
    world = make_objectnav_gym_env("studio", "red box", image_size=16)
    world.reset(seed=0)
    assert not world.target_reached()  # from the random start: not there
    _, _, terminated, _, info = world.step(DONE)  # a failed done is a wasted step (the paper's env)
    assert not terminated and not info["success"] and world.step_count == 1
    stopping = make_objectnav_gym_env("studio", "red box", image_size=16, done_ends_episode=True)
    stopping.reset(seed=0)
    _, _, terminated, _, info = stopping.step(DONE)  # the ObjectNav challenge's STOP: the episode ends, failed
    assert terminated and not info["success"]
    for _ in range(world.max_episode_steps - 1):  # done after done: the step limit still truncates
        _, _, terminated, truncated, _ = world.step(DONE)
    assert truncated and not terminated
    # put the agent 0.5 m in front of the box, facing it: done succeeds; facing away: it fails
    world.reset(seed=0)
    box = world.target.pos
    world.agent.pos = box + np.array([-(world.target.radius + 0.5), 0.0, 0.0])
    world.agent.dir = 0.0  # MiniWorld heading 0 looks along +x
    assert world.target_reached()
    _, reward, terminated, _, info = world.step(DONE)
    assert info["success"] and terminated and reward == 1.0
    world.reset(seed=0)
    world.agent.pos = world.target.pos + np.array([-(world.target.radius + 0.5), 0.0, 0.0])
    world.agent.dir = np.pi  # facing away
    assert not world.target_reached()
    # a wall between them blocks success (house: rooms split by walls at x = 3.5 and z = 3.5)
    house = make_objectnav_gym_env("house", "duck", image_size=16)
    house.reset(seed=0)
    assert not house.line_of_sight(np.array([3.0, 0.5]), np.array([4.0, 0.5])) and house.line_of_sight(np.array([3.0, 3.0]), np.array([1.0, 1.0]))


def test_expert_reaches_targets_and_seeded_layouts_repeat():
    successes = 0
    for scene, target in objectnav_tasks()[::3]:
        world = make_objectnav_gym_env(scene, target, image_size=16)
        world.reset(seed=1)
        expert, info = ObjectNavExpert(world), {}
        for _ in range(50):
            _, _, terminated, truncated, info = world.step(expert.act())
            if terminated or truncated:
                break
        successes += bool(info["success"])
    assert successes >= 3  # the expert succeeds on ~94% of episodes (12 tasks x 10 seeds)
    first = [make_objectnav_env("office", "potion", image_size=16, seed=5).reset()["pixels"] for _ in range(2)]
    assert torch.equal(first[0], first[1])


def test_discrete_actions_through_the_stack():
    """Random discrete exploration in a SerialEnv, stored in the replay buffer, and the MLP actor acting."""
    makers = make_objectnav_envs("studio", image_size=32, max_episode_steps=12)
    env = TransformedEnv(SerialEnv(2, list(makers.values())[:2]), InitTracker())
    env.set_seed(0)
    policy = DiscreteChunkedRandomPolicy(env.action_spec, chunk_len=3, probs=[0.5, 0.25, 0.25, 0.0], seed=0)
    buffer = HindsightReplayBuffer(10, horizon=4, batch_size=6, max_episode_steps=12, seed=0)
    for batch in Collector(env, policy, frames_per_batch=24, total_frames=48):
        assert batch["action"].dtype == torch.int64 and not (batch["action"] == DONE).any()
        buffer.extend(batch, task="go to the office chair")
    sample = buffer.sample()
    assert sample["action_chunk"].shape == (6, 4, 1)
    actor = GoalConditionedMLPActor(env.action_spec[0], image_size=32, discrete=True, encoder="small")
    out = actor(sample.select("pixels", "goal_pixels"))
    assert out["action"].shape == (6,) and set(out["action"].tolist()) <= {MOVE_AHEAD, TURN_LEFT, 2, DONE}
    single = make_objectnav_env("studio", "medkit", image_size=32, seed=0)
    td = single.rollout(3, _with_goal(actor))  # the goal: the current frame
    assert td["action"].shape == (3,)
    single.close()  # (the collector closed the SerialEnv when it was done)


def _with_goal(actor):
    from tensordict.nn import TensorDictSequential

    return TensorDictSequential(TensorDictModule(lambda p: p.clone(), in_keys=["pixels"], out_keys=["goal_pixels"]), actor)


def test_demos_and_oracle_plans_end_at_success():
    from torchrl.envs import Compose

    from torchrl_vg.envs.objectnav import ObjectNavOracle, record_objectnav_demos
    from torchrl_vg.envs.transforms import VideoSubgoalTransform

    demos = record_objectnav_demos("apartment", "blue ball", 2, image_size=32, seed=0, keep_actions=True)
    assert len(demos) == 2 and all(int(ep.actions[-1, 0]) == DONE for ep in demos)
    assert demos[0].frames.shape[1:] == (3, 32, 32) and demos[0].frames.shape[0] == demos[0].actions.shape[0] + 1
    env = TransformedEnv(
        make_objectnav_env("apartment", "blue ball", image_size=32, seed=0, sim_state=True),
        Compose(InitTracker(), VideoSubgoalTransform(ObjectNavOracle(image_size=32), steps_per_subgoal=4)),
    )
    td = env.reset()
    oracle = env.transform[1].video_model
    plan = env.transform[1].plans
    assert plan.shape == (7, 3, 32, 32) and oracle.last_success == [True] and torch.equal(td["goal_pixels"], plan[0])
    # the oracle plans from the env's state: replaying its expert in the env ends in success too
    world = env.base_env._env.unwrapped
    expert = ObjectNavExpert(world)
    for _ in range(50):
        _, _, terminated, truncated, info = world.step(expert.act())
        if terminated or truncated:
            break
    assert info["success"]
    assert torch.equal(torch.from_numpy(world.last_obs).permute(2, 0, 1), plan[-1])
    env.close()
