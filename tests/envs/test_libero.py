import json

import numpy as np
import pytest
import torch
from torchrl.envs import SerialEnv
from torchrl.envs.utils import check_env_specs

pytest.importorskip("libero.libero")
h5py = pytest.importorskip("h5py")

from torchrl_vg.envs.libero import PAPER_TASKS, make_libero_env, make_libero_envs, read_libero_demos  # noqa: E402

pytestmark = pytest.mark.slow  # each env build takes ~10 s


@pytest.fixture(scope="module")
def env():
    env = make_libero_env(PAPER_TASKS[0], image_size=32, max_episode_steps=6, seed=0)
    yield env
    if not env.is_closed:
        env.close()


def test_contract_specs_and_seeded_initial_states(env):
    check_env_specs(env)
    td = env.rollout(6)
    assert td["pixels"].dtype == torch.uint8 and td["pixels"].shape == (6, 3, 32, 32)
    assert td["pixels"].float().std() > 5 and env.task_text == "put the red mug on the left plate"
    assert env.action_spec.shape == (7,) and td["next", "truncated"][-1].item() and not td["next", "success"].any()
    env.set_seed(3)
    first = env.reset()["pixels"]
    env.set_seed(3)
    assert torch.equal(first, env.reset()["pixels"])


def test_frames_show_visual_geoms_only(env):
    """robosuite's collision geoms (group 0) cover the scene with flat boxes when drawn: none in the frame."""
    import mujoco

    env.reset()
    renderer = env._env.env.renderer  # PixelTaskWrapper -> LiberoGymEnv
    model = renderer.model
    assert (model.geom_group == 0).sum() > 50  # the table's and the robot's collision geoms
    drawn = [renderer.scene.geoms[i] for i in range(renderer.scene.ngeom)]
    geom_ids = [g.objid for g in drawn if g.objtype == mujoco.mjtObj.mjOBJ_GEOM]
    assert len(geom_ids) > 50 and all(model.geom_group[i] != 0 for i in geom_ids)


def test_success_fires_when_the_task_is_really_done(env):
    """Put the red mug on the left plate by hand (set its free joint), let it settle: success."""
    env.reset()
    task = env._env.env.env.env  # PixelTaskWrapper -> LiberoGymEnv -> ControlEnv -> the robosuite task
    (predicate, mug, plate), = task.parsed_problem["goal_state"]
    assert predicate == "on" and "mug" in mug and "plate" in plate
    assert not bool(env.rand_step()["next", "success"])
    sim = task.sim
    joint = task.objects_dict[mug].joints[0]
    qpos = np.array(sim.data.get_joint_qpos(joint))
    qpos[:3] = sim.data.body_xpos[sim.model.body_name2id(task.objects_dict[plate].root_body)] + np.array([0.0, 0.0, 0.05])
    sim.data.set_joint_qpos(joint, qpos)
    sim.forward()
    zero = env.full_action_spec.zero()
    success = False
    for _ in range(30):
        td = env.step(zero.clone())
        success = bool(td["next", "success"])
        if success:
            break
    assert success


def test_a_closed_env_raises_instead_of_hanging(env):
    # The last test of the shared env: a Collector that reaches total_frames closes its env, and
    # LIBERO's own reset loops forever on any error (``finally: continue``); ours names the problem.
    from torchrl.collectors import Collector
    from torchrl.envs.utils import RandomPolicy

    collector = Collector(env, RandomPolicy(env.action_spec), frames_per_batch=4, total_frames=4)
    for _ in collector:
        pass
    assert env.is_closed
    with pytest.raises(RuntimeError, match="is closed; make a new one"):
        env._env.env.reset()


def test_serial_env_of_a_scene():
    makers = make_libero_envs(PAPER_TASKS[4:6], image_size=16, max_episode_steps=3)
    env = SerialEnv(2, list(makers.values()))
    env.set_seed(0)
    td = env.rollout(3)
    assert td["pixels"].shape == (2, 3, 3, 16, 16) and list(env.task_text) == list(makers)
    env.close()


def test_demo_reader_on_a_file_in_libero_format(tmp_path):
    file = tmp_path / "LIVING_ROOM_SCENE6_put_the_red_mug_on_the_plate_demo.hdf5"
    frames = np.random.default_rng(0).integers(0, 255, (2, 6, 8, 8, 3), dtype=np.uint8)
    with h5py.File(file, "w") as h:
        data = h.create_group("data")
        data.attrs["problem_info"] = json.dumps({"language_instruction": "put the red mug on the plate"})
        for i in range(2):
            g = data.create_group(f"demo_{i}")
            g.create_dataset("obs/agentview_rgb", data=frames[i])
            g.create_dataset("actions", data=np.full((6, 7), i, np.float64))
    demos = read_libero_demos(file, keep_actions=True)
    assert len(demos) == 2 and demos[1].task_text == "put the red mug on the plate"
    assert torch.equal(demos[0].frames, torch.from_numpy(frames[0]).permute(0, 3, 1, 2).flip(-1, -2))
    assert demos[1].actions.shape == (5, 7) and (demos[1].actions == 1).all()
    assert read_libero_demos(file).episodes[0].actions is None
    (tmp_path / "bad.hdf5").write_bytes(b"nope")
    with pytest.raises(ValueError, match="not a readable LIBERO hdf5"):
        read_libero_demos(tmp_path / "bad.hdf5")


def test_capped_textures_draw_the_same_frames():
    """The default 1024-pixel textures (a GL copy of ~0.1 GB instead of ~0.6 per renderer) against the files' own."""
    capped = make_libero_env(PAPER_TASKS[0], image_size=32, max_episode_steps=6, seed=0)
    full = make_libero_env(PAPER_TASKS[0], image_size=32, max_episode_steps=6, seed=0, max_texture_size=None)
    assert capped._env.env.renderer.model.tex_width.max() == 4096  # the live model keeps its textures; only the GL upload is capped
    capped.set_seed(5)
    full.set_seed(5)
    assert (capped.reset()["pixels"].float() - full.reset()["pixels"].float()).abs().mean() < 0.5
    capped.close()
    full.close()
