"""LIBERO's scripted expert, its demos and its oracle, on real LIBERO tasks."""

import importlib.util

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_vg.data import LiberoExpertPolicy, LiberoOracle, record_libero_demos
from torchrl_vg.envs.libero import PAPER_TASKS, make_libero_env
from torchrl_vg.envs.pixel_env import find_pixel_wrapper

pytestmark = [pytest.mark.slow, pytest.mark.skipif(importlib.util.find_spec("libero") is None, reason="LIBERO is not installed")]


def test_expert_succeeds_from_the_tasks_initial_states():
    """The pudding box onto a region of the table: every attempt succeeds (a mug by its rim onto a plate: the oracle's
    test below and record_libero_demos' example; all 8 tasks, 10 attempts each: docs/results.md)."""
    task = PAPER_TASKS[5]
    demos = record_libero_demos(task, 3, image_size=16, seed=3, progress=False)
    assert len(demos) == 3 and demos.n_failed == 0
    assert all(40 < ep.frames.shape[0] < 150 for ep in demos)  # the whole pick and place, well inside the 200-step limit
    assert demos[0].frames.dtype == torch.uint8 and demos[0].task == task
    assert not torch.equal(demos[0].frames[0], demos[1].frames[0])  # fresh placements of the objects, not one fixed state


def test_oracle_plans_from_the_envs_exact_state_and_reaches_success():
    task = PAPER_TASKS[6]
    env = make_libero_env(task, image_size=16, seed=5, sim_state=True)
    td = env.reset()
    oracle = LiberoOracle(image_size=16, num_frames=4)
    plan = oracle.generate(td["pixels"][None], [env.task_text], sim_state=td["sim_state"][None])
    assert plan.shape == (1, 4, 3, 16, 16) and plan.dtype == torch.uint8 and oracle.last_success == [True]
    # its copy started where the env stands: the same state, the same frame (within a grey level: two renderers)
    copy, _ = oracle._sims[env.task_text]
    copy.env.set_init_state(td["sim_state"].double().numpy())
    assert np.array_equal(copy.env.get_sim_state(), td["sim_state"].numpy())
    assert np.abs(copy.render_pixels().astype(int) - td["pixels"].numpy().astype(int)).max() <= 1
    with pytest.raises(ValueError, match=r"needs the env's sim_state: make the env with make_libero_env\(\.\.\., sim_state=True\)"):
        oracle.generate(td["pixels"][None], [env.task_text])
    with pytest.raises(ValueError, match="LIBERO's oracle plans the paper's tasks"):
        oracle.generate(td["pixels"][None], ["open the door"], sim_state=td["sim_state"][None])
    # the expert on the env's own model (no second build) refuses an env without the state it reads, and another task's env
    base = find_pixel_wrapper(env).unwrapped
    expert = LiberoExpertPolicy(task, env=base)
    # rows of a batch are separate episodes: a row that starts again (is_init) restarts its phases, the other goes on
    state = td["sim_state"].double()
    batch = TensorDict({"sim_state": torch.stack([state, state]), "is_init": torch.ones(2, 1, dtype=torch.bool)}, [2])
    for _ in range(3):
        expert(batch)
        batch["is_init"] = torch.zeros(2, 1, dtype=torch.bool)
    assert expert._rows[0]["steps"] == expert._rows[1]["steps"] == 3
    batch["is_init"] = torch.tensor([[True], [False]])
    action = expert(batch)["action"]
    assert action.shape == (2, 7) and expert._rows[0]["steps"] == 1 and expert._rows[1]["steps"] == 4
    with pytest.raises(KeyError, match="make the env with make_libero_env"):
        expert(TensorDict({"is_init": torch.ones(1, dtype=torch.bool)}, []))
    with pytest.raises(KeyError, match="wrap the env with torchrl's InitTracker"):
        expert(TensorDict({"sim_state": td["sim_state"]}, []))
    with pytest.raises(ValueError, match="-D flattened sim state .* got 5-D"):
        expert(TensorDict({"sim_state": torch.zeros(5, dtype=torch.float64), "is_init": torch.ones(1, dtype=torch.bool)}, []))
    with pytest.raises(ValueError, match="not 'LIVING_ROOM_SCENE5_put_the_red_mug_on_the_left_plate': give the expert an env of its own task"):
        LiberoExpertPolicy(PAPER_TASKS[0], env=base)
    env.close()
