import importlib.util

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase

from torchrl_vg import keys
from torchrl_vg.exploration import GraspPrimitive
from torchrl_vg.exploration.grasp_primitive import PROBES


class Recorder(TensorDictModuleBase):
    """An acting policy that writes a fixed action and records the ``is_init`` it was called with."""

    def __init__(self, value: float = 0.3) -> None:
        super().__init__()
        self.value, self.seen = value, []
        self.in_keys, self.out_keys = [keys.PIXELS, keys.IS_INIT], [keys.ACTION]

    def forward(self, td):
        self.seen.append(td.get(keys.IS_INIT).reshape(-1).clone())
        td.set(keys.ACTION, torch.full((*td.batch_size, 7), self.value))
        return td


def observation(n: int, *, depth: float, z: float) -> TensorDict:
    return TensorDict({keys.PIXELS: torch.zeros(n, 3, 8, 8, dtype=torch.uint8), keys.IS_INIT: torch.ones(n, 1, dtype=torch.bool),
                       keys.EEF_POS: torch.tensor([[0.1, 0.0, z]]).expand(n, 3).clone(),
                       keys.WRIST_DEPTH: torch.full((n, 128, 128), depth)}, [n])


def run(grasp: GraspPrimitive, td: TensorDict, steps: int) -> torch.Tensor:
    actions = []
    for _ in range(steps):
        actions.append(grasp(td).get(keys.ACTION).clone())
        td.set(keys.IS_INIT, torch.zeros_like(td.get(keys.IS_INIT)))
    return torch.stack(actions, 1)  # [n, steps, 7]


def test_the_release_sequence_over_an_object():
    """Probe after every 8 policy steps; an object under a low gripper: 16 descent steps, 8 closing, then the policy
    again with the gripper closed; before the grasp the gripper is held open."""
    inner = Recorder()
    grasp = GraspPrimitive(inner, descent=(-0.105, -0.105))
    actions = run(grasp, observation(1, depth=0.05, z=0.5), 40)[0]
    assert torch.allclose(actions[:8, :6], torch.full((8, 6), 0.3)) and (actions[:8, 6] == -0.98).all()
    descend, close = actions[8:24], actions[24:32]
    assert torch.allclose(descend[:, 2], torch.tensor(-0.105)) and (descend[:, [0, 1, 3, 4, 5, 6]] == 0).all()
    assert (close[:, :6] == 0).all() and torch.allclose(close[:, 6], torch.tensor(0.98))
    assert torch.allclose(actions[32:, :6], torch.full((8, 6), 0.3)) and torch.allclose(actions[32:, 6], torch.tensor(0.98))
    assert grasp.grasps == 1  # at most once per episode
    # the acting policy replans from the new view after the grasp (its is_init raised once), not in between
    raised = [i for i, flags in enumerate(inner.seen) if flags.all()]
    assert raised == [0, 32]


@pytest.mark.parametrize("depth, z", [(0.20, 0.55), (0.05, 0.60)])  # bare table (|z - d| = 0.35); an object but the gripper too high
def test_no_grasp_without_an_object_under_a_low_gripper(depth, z):
    grasp = GraspPrimitive(Recorder())
    actions = run(grasp, observation(1, depth=depth, z=z), 34)[0]
    assert grasp.grasps == 0 and (actions[:, 6] == -0.98).all() and torch.allclose(actions[:, 2], torch.tensor(0.3))


def test_rows_keep_their_own_state_and_restart_on_reset():
    grasp = GraspPrimitive(Recorder(), check_every=2, down_steps=2, close_steps=1, descent=(-0.5, -0.5))
    td = observation(2, depth=0.05, z=0.5)
    td[keys.EEF_POS][1, 2] = 0.7  # row 1 is too high: it never grasps
    run(grasp, td, 3)  # row 0 fires at its 3rd step
    state = td.get(keys.GRASP_STATE)
    assert state[0, 0] == 1 and state[1, 0] == -1 and state[0, 2] == -0.5
    td[keys.IS_INIT][0] = True  # row 0's episode ends: armed again
    grasp(td)
    assert td.get(keys.GRASP_STATE)[0, 0] == -1 and td.get(keys.ACTION)[0, 6] == -0.98


def test_the_env_gives_the_descent_range_and_the_band_is_read_where_the_release_reads_it():
    grasp = GraspPrimitive(Recorder(), check_every=1)
    td = observation(1, depth=0.20, z=0.5)
    td[keys.WRIST_DEPTH][0, 23:32, 45:83] = 0.02  # something close in rows 18-25 %, columns 35-65 % of the upright image
    td.set(keys.GRASP_DESCENT, torch.tensor([[-0.99, -0.98]]))
    actions = run(grasp, td, 3)[0]
    assert grasp.grasps == 1 and -0.99 <= actions[1, 2] <= -0.98
    elsewhere = observation(1, depth=0.20, z=0.5)
    elsewhere[keys.WRIST_DEPTH][0, 96:106, 45:83] = 0.02  # the same object near the fingers at the bottom: not the band
    assert not grasp.probe(elsewhere[keys.WRIST_DEPTH], elsewhere[keys.EEF_POS]).any()


def test_the_calibrated_probe_reads_its_band_and_the_depth_instead_of_the_height():
    calibrated = GraspPrimitive(Recorder(), **PROBES["calibrated"])
    td = observation(1, depth=0.20, z=0.60)  # a gripper above the release's 0.56 m (the tall red mug's grasp point is)
    td[keys.WRIST_DEPTH][0, 72:96, 45:83] = 0.17  # rows 56-75 %: something tall seen (|z - depth| = 0.43) and near (0.17 m)
    assert calibrated.probe(td[keys.WRIST_DEPTH], td[keys.EEF_POS]).item()
    assert not GraspPrimitive(Recorder(), **PROBES["release"]).probe(td[keys.WRIST_DEPTH], td[keys.EEF_POS]).item()
    far = observation(1, depth=0.20, z=0.60)
    far[keys.WRIST_DEPTH][0, 72:96, 45:83] = 0.19  # the same object seen farther than the descent reaches
    assert not calibrated.probe(far[keys.WRIST_DEPTH], far[keys.EEF_POS]).item()


def test_missing_probe_and_bad_arguments_are_named():
    td = observation(1, depth=0.2, z=0.5).exclude(keys.WRIST_DEPTH)
    with pytest.raises(KeyError, match="grasp_probe=True"):
        GraspPrimitive(Recorder())(td)
    with pytest.raises(ValueError, match="band="):
        GraspPrimitive(Recorder(), band=((0.3, 0.2), (0.35, 0.65)))
    with pytest.raises(ValueError, match="check_every=0"):
        GraspPrimitive(Recorder(), check_every=0)


@pytest.mark.slow  # a LIBERO env takes ~10 s to build
@pytest.mark.skipif(importlib.util.find_spec("libero") is None, reason="LIBERO is not installed")
def test_on_a_real_libero_env_the_probe_reads_the_table_and_a_grasp_descends_and_closes_the_gripper():
    """The env gives what the primitive reads; high above the table nothing fires; a grasp (its state set as the probe
    sets it) descends and closes the fingers on a real LIBERO scene, from the start pose (free space below); just above
    the mug's rim the calibrated probe fires and the release's does not (its band sees the table beyond the fingers)."""
    from torchrl_vg.envs.libero import PAPER_TASKS, make_libero_env

    env = make_libero_env(PAPER_TASKS[0], image_size=32, max_episode_steps=400, grasp_probe=True, seed=0)
    try:
        td = env.reset()
        assert td[keys.WRIST_DEPTH].shape == (128, 128) and td[keys.WRIST_DEPTH].dtype == torch.float32
        assert torch.allclose(td[keys.GRASP_DESCENT], torch.tensor([-0.11, -0.10]))
        grasp = GraspPrimitive(Recorder())
        assert not grasp.probe(td[keys.WRIST_DEPTH][None], td[keys.EEF_POS][None]).item()  # at the start: high above the table
        task = env._env.env.env.env  # PixelTaskWrapper -> LiberoGymEnv -> ControlEnv -> the robosuite task
        sim = task.sim
        fingers = task.robots[0].gripper.joints
        opened = sum(abs(sim.data.get_joint_qpos(j)) for j in fingers)
        td.set(keys.IS_INIT, torch.zeros(1, dtype=torch.bool)).set(keys.GRASP_STATE, torch.tensor([0.0, 8.0, -0.105]))
        z0 = float(td[keys.EEF_POS][2])
        for _ in range(24):  # a grasp under way: 16 descent steps, 8 closing
            td = grasp(td)
            td = env.step(td)["next"].update(td.select(keys.GRASP_STATE, keys.IS_INIT))
        assert float(td[keys.EEF_POS][2]) < z0 - 0.01  # seen: ~2 cm down (OSC lags the 16 x 5 mm asked for)
        assert sum(abs(sim.data.get_joint_qpos(j)) for j in fingers) < 0.8 * opened  # the fingers closed
        assert td[keys.GRASP_STATE][0] == 24  # the scripted part done: the policy acts again, the gripper closed
        # over the mug, 5 mm above the scripted expert's grasp point (its rim): the calibrated probe fires, the release's not
        from torchrl_vg.data import LiberoExpertPolicy
        from torchrl_vg.data.libero_expert import move_towards
        from torchrl_vg.envs.pixel_env import find_pixel_wrapper

        base = find_pixel_wrapper(env).unwrapped
        td = env.reset()
        expert = LiberoExpertPolicy(PAPER_TASKS[0], env=base)
        grasp_point = expert.grasp_point(base.env.get_sim_state())
        for target in (grasp_point + [0.0, 0.0, 0.10], grasp_point + [0.0, 0.0, 0.005]):  # above it first, then down
            for _ in range(100):
                if abs(target - base.eef_pos()).max() < 0.004:
                    break
                base.step(move_towards(target, base.eef_pos(), -1.0))
        depth, eef = torch.from_numpy(base.wrist_depth())[None], torch.from_numpy(base.eef_pos())[None]
        assert GraspPrimitive(Recorder(), **PROBES["calibrated"]).probe(depth, eef).item()
        assert not GraspPrimitive(Recorder(), **PROBES["release"]).probe(depth, eef).item()
    finally:
        env.close()
