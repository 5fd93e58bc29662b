"""The TorchRL layer of the env contract (PixelTaskEnv): specs, actions, success, seeding, forwarding."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from torchrl.envs import SerialEnv
from torchrl.envs.utils import check_env_specs

from torchrl_vg.envs import PixelTaskEnv, PixelTaskWrapper, to_torchrl


class GridEnv(gym.Env):
    """A walker on a line: discrete moves (start=1 to test offsets), success at the right end, 6-step episodes."""

    def __init__(self, start=1):
        self.observation_space = gym.spaces.Box(0, 9, (1,), np.float64)
        self.action_space = gym.spaces.Discrete(3, start=start)  # start: left, start+1: stay, start+2: right
        self.start, self.closed = start, False

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.t = int(self.np_random.integers(0, 5)), 0
        return np.array([self.pos], np.float64), {}

    def step(self, action):
        self.pos = min(max(self.pos + int(action) - self.start - 1, 0), 9)
        self.t += 1
        return np.array([self.pos], np.float64), float(self.pos), self.pos == 9, self.t >= 6, {"success": self.pos == 9}

    def close(self):
        self.closed = True


def wrap(env, **kwargs):
    frame = lambda: np.full((3, 4, 4), env.pos * 10, np.uint8)  # noqa: E731
    return PixelTaskWrapper(env, render_pixels=frame, task_name="grid", task_text="walk right", state_fn=lambda o: o, **kwargs)


@pytest.mark.parametrize("categorical", [True, False])
def test_discrete_actions_reach_the_env_as_its_own_ints(categorical):
    env = to_torchrl(wrap(GridEnv(start=1)), categorical_actions=categorical, seed=0)
    check_env_specs(env)
    td = env.reset()
    start = int(td["observation"].item())
    right = torch.tensor(2) if categorical else torch.tensor([0, 0, 1])  # index 2 = the env's action start+2 = right
    td = env.step(td.set("action", right))
    assert int(td["next", "observation"].item()) == min(start + 1, 9)
    assert td["next", "pixels"].dtype == torch.uint8 and td["next", "pixels"][0, 0, 0] == 10 * min(start + 1, 9)
    assert td["next", "reward"].dtype == torch.float32 and td["next", "reward"].shape == (1,)


def test_success_done_truncation_and_specs_follow_the_env():
    env = to_torchrl(wrap(GridEnv(start=0)), categorical_actions=True, seed=0)
    assert env.observation_spec["observation"].dtype == torch.float32  # the state is float32 (PixelTaskWrapper)
    assert env.observation_spec["pixels"].dtype == torch.uint8 and env.action_spec.space.n == 3
    rollout = env.rollout(20, lambda td: td.set("action", torch.tensor(2)), break_when_any_done=True)
    last = rollout[-1]["next"]
    reached = bool(last["observation"].item() == 9)
    assert bool(last["success"].item()) == reached == bool(last["terminated"].item())
    assert bool(last["done"].item()) and bool(last["truncated"].item()) == (rollout.shape[0] == 6)
    assert not rollout["next", "success"][:-1].any()


def test_seeding_repeats_layouts_and_attributes_forward_in_batched_envs():
    def starts(seed):
        env = to_torchrl(wrap(GridEnv()), seed=seed)
        return [int(env.reset()["observation"].item()) for _ in range(6)]

    assert starts(3) == starts(3) and starts(3) != starts(4)
    env = to_torchrl(wrap(GridEnv()))
    assert env.task_text == "walk right" and env.task_name == "grid" and isinstance(env._env, PixelTaskWrapper)
    with pytest.raises(AttributeError, match="no_such_attribute"):
        env.no_such_attribute
    serial = SerialEnv(2, lambda: to_torchrl(wrap(GridEnv()), categorical_actions=True))
    serial.reset()  # a batched env forwards attributes once its workers are up
    assert serial.task_text == ["walk right", "walk right"]
    check_env_specs(serial)
    serial.close()


def test_close_reaches_the_gym_env_and_bad_envs_are_clear_errors():
    raw = GridEnv()
    env = to_torchrl(wrap(raw))
    env.close()
    assert raw.closed and env.is_closed
    with pytest.raises(TypeError, match="PixelTaskWrapper"):
        PixelTaskEnv(GridEnv())
    tuple_space = wrap(GridEnv())
    tuple_space.action_space = gym.spaces.Tuple([gym.spaces.Discrete(2)])
    with pytest.raises(TypeError, match="Box or Discrete"):
        PixelTaskEnv(tuple_space)
