import mujoco
import pytest
import torch
from torchrl.envs import SerialEnv
from torchrl.envs.utils import check_env_specs

from torchrl_vg.envs.kitchen import KITCHEN_TASKS, make_kitchen_env, make_kitchen_envs

pytestmark = pytest.mark.metaworld  # a real MuJoCo env (the same marker as the other real envs)

# kitchen joints (qpos indices) and a value inside each subtask's goal region
DONE_STATE = {"microwave": ({22: -0.75}), "slide cabinet": ({19: 0.37}), "light switch": ({17: -0.69, 18: -0.05})}


def test_contract_and_specs():
    env = make_kitchen_env("microwave", image_size=32, seed=0)
    check_env_specs(env)
    td = env.rollout(4)
    assert td["pixels"].dtype == torch.uint8 and td["pixels"].shape == (4, 3, 32, 32)
    assert td["next", "success"].dtype == torch.bool and not td["next", "success"].any()
    assert env.task_text == "open the microwave door" and env.action_spec.shape == (9,)
    assert td["pixels"].float().std() > 10  # a real picture, not a blank frame
    env.close()


@pytest.mark.parametrize("task", sorted(DONE_STATE))
def test_success_fires_when_the_subtask_is_really_done(task):
    env = make_kitchen_env(task, image_size=16, seed=0)
    env.reset()
    raw = env._env.unwrapped
    assert not bool(env.rand_step()["next", "success"])
    for index, value in DONE_STATE[task].items():
        raw.data.qpos[index] = value
    mujoco.mj_forward(raw.model, raw.data)
    td = env.rand_step()
    assert bool(td["next", "success"]), task
    env.close()


def test_seeded_resets_repeat_and_serial_env():
    frames = []
    for _ in range(2):
        env = make_kitchen_env("kettle", image_size=16, seed=3)
        frames.append(torch.stack([env.reset()["pixels"] for _ in range(2)]))
        env.close()
    assert torch.equal(frames[0], frames[1])
    makers = make_kitchen_envs(KITCHEN_TASKS[:2], image_size=16, max_episode_steps=5)
    env = SerialEnv(2, list(makers.values()))
    env.set_seed(0)
    td = env.rollout(6, break_when_any_done=False)
    assert td["pixels"].shape == (2, 6, 3, 16, 16) and list(env.task_text) == list(makers)
    env.close()


def test_unknown_task_is_refused():
    with pytest.raises(ValueError, match="unknown kitchen task 'oven'"):
        make_kitchen_env("oven")
    with pytest.raises(ValueError, match=r"unknown kitchen tasks \['microwav'\]; use any of"):
        make_kitchen_envs(("microwave", "microwav"))
