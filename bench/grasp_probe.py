"""The grasp primitive's probe on real LIBERO renders: does it fire over the object, not over the bare table, and does
the grasp it then scripts lift the object?

For each task and initial state, the gripper (open) is driven over the task's object, at the scripted expert's grasp
point (:class:`~torchrl_vg.data.LiberoExpertPolicy`), 10 cm above it, and lowered slowly (z action -0.3) to the grasp
height; the probe (:meth:`~torchrl_vg.exploration.GraspPrimitive.probe`) is read at every step. Where it fires, the
primitive's own scripted grasp runs (16 steps down at the task's descent, 8 closing), then the arm lifts 8 cm: a
*lift* is the object 4 cm or more above where it stood. The same descent 20 cm along y from the grasp point, towards the
middle of the table, counts false fires (mostly bare table; now and then another object). Each env reset is seeded by
the state's number and draws one of the task's 50 fixed initial states. Every probe of
:data:`~torchrl_vg.exploration.grasp_primitive.PROBES` is measured on the same episodes.

    python bench/grasp_probe.py                       # scene 5's and 6's mug and pudding tasks, 4 initial states each
    python bench/grasp_probe.py --tasks 1 5 7 --first-state 4     # tasks and states the calibration did not see
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

import torchrl_vg

torchrl_vg.setup_headless()


def drive(env, target, grip: float, steps: int, tol: float = 0.004) -> None:
    from torchrl_vg.data.libero_expert import move_towards

    for _ in range(steps):
        if np.linalg.norm(target - env.eef_pos()) < tol:
            return
        env.step(move_towards(target, env.eef_pos(), grip))


def trial(env, expert, probe, over_object: bool, state: int) -> tuple[bool, bool]:
    """(fired, lifted) of one slow descent with ``probe``."""
    from torchrl_vg.envs.libero import grasp_descent

    env.reset(seed=state)
    point = expert.grasp_point(env.env.get_sim_state())
    if not over_object:  # 20 cm along y, towards the middle of the table
        point[1] += 0.2 if point[1] < 0 else -0.2
    body = expert._object
    start = env.env.sim.data.body_xpos[body][2]
    drive(env, point + [0, 0, 0.10], -1.0, 100)
    descent = np.mean(grasp_descent(env.task_name))
    for _ in range(60):
        fired = bool(probe.probe(torch.from_numpy(env.wrist_depth())[None], torch.from_numpy(env.eef_pos())[None])[0])
        if fired:
            for _ in range(probe.down_steps):
                env.step(np.array([0, 0, descent, 0, 0, 0, 0]))
            for _ in range(probe.close_steps):
                env.step(np.array([0, 0, 0, 0, 0, 0, probe.force]))
            drive(env, env.eef_pos() + [0, 0, 0.08], probe.force, 30, tol=0.01)
            return True, bool(env.env.sim.data.body_xpos[body][2] - start > 0.04)
        if env.eef_pos()[2] < point[2]:
            break
        env.step(np.array([0, 0, -0.3, 0, 0, 0, -1.0]))
    return False, False


def main() -> None:
    from tensordict.nn import TensorDictModule

    from torchrl_vg.data import LiberoExpertPolicy
    from torchrl_vg.envs.libero import PAPER_TASKS, LiberoGymEnv
    from torchrl_vg.exploration import GraspPrimitive
    from torchrl_vg.exploration.grasp_primitive import PROBES

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", type=int, nargs="+", default=[0, 2, 3, 4, 6], help="indices of PAPER_TASKS")
    parser.add_argument("--states", type=int, default=4, help="initial states per task")
    parser.add_argument("--first-state", type=int, default=0, help="the first reset's seed (each seed draws one of the task's fixed states)")
    args = parser.parse_args()
    still = TensorDictModule(torch.nn.Identity(), in_keys=["pixels"], out_keys=["action"])
    probes = {name: GraspPrimitive(still, **kwargs) for name, kwargs in PROBES.items()}
    counts = {name: {"fired": 0, "lifted": 0, "false": 0} for name in probes}
    for index in args.tasks:
        task = PAPER_TASKS[index]
        env = LiberoGymEnv(task, image_size=16, max_episode_steps=10**6, wrist_depth_size=128)
        expert = LiberoExpertPolicy(task, env=env)
        for state in range(args.first_state, args.first_state + args.states):
            for name, probe in probes.items():
                fired, lifted = trial(env, expert, probe, True, state)
                counts[name]["fired"] += fired
                counts[name]["lifted"] += lifted
                counts[name]["false"] += trial(env, expert, probe, False, state)[0]
        env.close()
        print(f"{task}: " + "; ".join(f"{n} fired {c['fired']} lifted {c['lifted']} false {c['false']}" for n, c in counts.items()), flush=True)
    n = len(args.tasks) * args.states
    print("\n| probe | fires over the object | lifts it | fires over the bare table |\n|---|---|---|---|")
    for name, c in counts.items():
        print(f"| {name} | {c['fired']} / {n} | {c['lifted']} / {n} | {c['false']} / {n} |")


if __name__ == "__main__":
    main()
