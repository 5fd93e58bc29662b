import gymnasium as gym
import gymnasium_robotics
import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from torchrl_vg.envs import make_gym_env

gym.register_envs(gymnasium_robotics)


class DotEnv(gym.Env):
    """A 2-D point that renders itself as a white dot; it reports no success of its own."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, render_mode="rgb_array", size=(40, 60)):
        self.render_mode, self.size = render_mode, size
        self.observation_space = gym.spaces.Box(0, 1, (2,), np.float32)
        self.action_space = gym.spaces.Box(-0.1, 0.1, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = self.np_random.uniform(0.2, 0.8, 2).astype(np.float32)
        return self.pos.copy(), {}

    def step(self, action):
        self.pos = np.clip(self.pos + action, 0, 1).astype(np.float32)
        return self.pos.copy(), 0.0, False, False, {"dist": float(np.abs(self.pos - 0.5).sum())}

    def render(self):
        img = np.zeros((*self.size, 3), np.uint8)
        row, col = (self.pos * (np.array(self.size) - 1)).astype(int)
        img[row, col] = 255
        return img


def test_fetch_through_the_fast_mujoco_renderer():
    env = make_gym_env("FetchReach-v4", image_size=48, task_text="reach the red dot", seed=0, state=True)
    check_env_specs(env)
    td = env.rollout(5)
    assert td["pixels"].shape == (5, 3, 48, 48) and td["pixels"].dtype == torch.uint8
    assert td["pixels"].float().std() > 5
    assert td["observation"].shape == (5, 16)  # 3-D achieved + 3-D desired goal + 10-D observation
    assert td["next", "success"].dtype == torch.bool
    assert env.task_text == "reach the red dot" and env.task_name == "FetchReach-v4"
    env.close()


def test_success_comes_from_is_success():
    """FetchReach succeeds when the gripper is within 5 cm of the goal: drive it there."""
    env = make_gym_env("FetchReach-v4", image_size=32, task_text="reach", seed=0, state=True)
    td = env.reset()
    successes = []
    for _ in range(40):
        obs = td["observation"]
        grip, goal = obs[:3], obs[3:6]  # Dict spaces flatten in key order: achieved, desired, observation
        td["action"] = torch.cat([((goal - grip) * 10).clamp(-1, 1), torch.zeros(1)])
        td = env.step(td)
        successes.append(bool(td["next", "success"]))
        td = td["next"]
    assert not successes[0] and successes[-1]
    env.close()


def test_env_renderer_is_resized_and_user_success_fn():
    base = gym.make("FetchReach-v4", render_mode="rgb_array")  # renders 480x480 itself
    env = make_gym_env(base, image_size=(24, 32), task_text="reach", renderer="env", success_fn=lambda info: True)
    td = env.rollout(2)
    assert td["pixels"].shape == (2, 3, 24, 32) and td["pixels"].dtype == torch.uint8
    assert td["next", "success"].all()
    env.close()


def test_missing_success_is_a_clear_error():
    env = make_gym_env(DotEnv(), image_size=32, task_text="go to the centre")
    with pytest.raises(ValueError, match="reports no success in info.*success_fn"):
        env.rollout(2)
    env.close()


def test_bad_inputs():
    with pytest.raises(ValueError, match="task_text=''"):
        make_gym_env("FetchReach-v4", image_size=32, task_text="")
    with pytest.raises(ValueError, match="render_mode=None"):
        make_gym_env(DotEnv(render_mode=None), image_size=32, task_text="x", success_fn=lambda i: False)
    with pytest.raises(ValueError, match="gymnasium cannot make 'NoSuchEnv-v0'"):
        make_gym_env("NoSuchEnv-v0", image_size=32, task_text="x")
    with pytest.raises(ValueError, match="renderer='mujoco' needs a MuJoCo-based env"):
        make_gym_env(DotEnv(), image_size=32, task_text="x", renderer="mujoco")


def test_own_env_pixels_match_its_render_and_success_fn_sees_info():
    base = DotEnv()
    env = make_gym_env(
        base, image_size=(40, 60), task_text="go to the centre", success_fn=lambda info: info["dist"] < 0.3, seed=0
    )
    check_env_specs(env)
    td = env.reset()
    np.testing.assert_array_equal(td["pixels"].permute(1, 2, 0).numpy(), base.render())
    assert td["pixels"].sum() == 3 * 255  # exactly one white dot, not resized
    td["action"] = torch.zeros(2)
    out = env.step(td)
    assert bool(out["next", "success"]) == (abs(base.pos - 0.5).sum() < 0.3)
    env.close()


class FloatDotEnv(DotEnv):
    def render(self):
        return super().render().astype(np.float32) / 255


def test_float_frames_are_refused_not_cast_to_black():
    with pytest.raises(ValueError, match="env.render\\(\\) returned float32 frames; render uint8 RGB"):
        make_gym_env(FloatDotEnv(), image_size=(40, 60), task_text="reach", seed=0).reset()


def test_max_episode_steps_truncates_ids_and_instances():
    by_id = make_gym_env("FetchReach-v4", image_size=16, task_text="reach", max_episode_steps=4, seed=0)
    td = by_id.rollout(20)
    assert td.shape == (4,) and td["next", "truncated"][:, 0].tolist() == [False, False, False, True]
    by_id.close()
    own = make_gym_env(DotEnv(), image_size=(40, 60), task_text="x", success_fn=lambda i: False, max_episode_steps=3, seed=0)
    td = own.rollout(20)  # DotEnv has no limit of its own
    assert td.shape == (3,) and td["next", "truncated"][-1].item() and td["next", "done"][-1].item()
    assert not td["next", "terminated"].any()
    own.close()


def test_max_episode_steps_bad_values_and_conflicts():
    with pytest.raises(ValueError, match="max_episode_steps=0 must be a positive int"):
        make_gym_env(DotEnv(), image_size=32, task_text="x", max_episode_steps=0)
    with pytest.raises(ValueError, match="max_episode_steps=5 and make_kwargs\\['max_episode_steps'\\]=7"):
        make_gym_env("FetchReach-v4", image_size=32, task_text="x", max_episode_steps=5, make_kwargs={"max_episode_steps": 7})
