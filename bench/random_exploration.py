"""What the random-chunk bootstrap reaches, with the gripper drawn as one discrete -1 / +1 per chunk
(the paper: "the gripper action is discretized to -1 and 1") or continuous like the other dims.

    python bench/random_exploration.py [--task door-open-v3] [--episodes 100] [--steps 120] [--image-size 64]

For each setting, the same number of episodes on the same layouts (the collector's seeds), with the
random policy of ``VideoGuidedCollector`` (chunks of 24 steps, sigma 0.003): the share of episodes that
succeed, and how far the task's object moved (the largest displacement of the object position in
Meta-World's state, e.g. the door handle as the door swings), averaged, and the share of episodes
that moved it more than 2 cm; the hand's reach (the spread of its positions). Both policies have the
same seed, so their arm chunks are the same draws: only the gripper differs. The settings alternate
episode by episode on one core, so they share the machine's load.
"""

from __future__ import annotations

import argparse
import statistics

import torch
from torchrl.envs import InitTracker, TransformedEnv

import torchrl_vg

torchrl_vg.setup_headless()  # MUJOCO_GL (egl unless set) before anything imports mujoco; triton before GL
from torchrl_vg import keys
from torchrl_vg.collectors.video_guided_collector import episode_seed
from torchrl_vg.envs import make_metaworld_env
from torchrl_vg.exploration import ChunkedRandomPolicy


def episode_stats(env, policy, seed: int, steps: int) -> dict:
    """One random episode from the layout of ``seed``: success, the object's largest displacement, the hand's positions."""
    env.set_seed(seed)
    td = env.rollout(steps, policy, break_when_any_done=False)
    state = torch.cat([td[keys.OBSERVATION][:1], td["next", keys.OBSERVATION]])  # [T + 1, 39]: hand 0:3, gripper 3, object 4:7
    moved = (state[:, 4:7] - state[0, 4:7]).norm(dim=-1).max()
    return {"success": bool(td["next", keys.SUCCESS].any()), "moved_m": float(moved), "hand": state[:, 0:3]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="door-open-v3")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--steps", type=int, default=120)
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    env = TransformedEnv(make_metaworld_env(args.task, image_size=args.image_size, max_episode_steps=args.steps, state="full"), InitTracker())
    settings = {"discrete gripper (gripper_dims=(3,))": (3,), "continuous gripper (gripper_dims=())": ()}
    policies = {name: ChunkedRandomPolicy(env.action_spec, chunk_len=24, sigma=0.003, gripper_dims=dims, seed=0) for name, dims in settings.items()}
    results = {name: [] for name in settings}
    for i in range(args.episodes):
        for name, policy in policies.items():
            results[name].append(episode_stats(env, policy, episode_seed(0, 0, "random", i), args.steps))
    env.close()
    print(f"{args.task}: {args.episodes} random-chunk episodes of {args.steps} steps per setting, same layouts")
    print(f"{'setting':<40} {'success %':>9} {'object moved (cm, mean)':>24} {'moved > 2 cm %':>15} {'hand spread (cm)':>17}")
    for name, runs in results.items():
        moved = [r["moved_m"] for r in runs]
        spread = torch.cat([r["hand"] for r in runs]).std(0).mean()
        print(f"{name:<40} {100 * statistics.mean(r['success'] for r in runs):>9.0f} {100 * statistics.mean(moved):>24.2f} "
              f"{100 * statistics.mean(m > 0.02 for m in moved):>15.0f} {100 * float(spread):>17.1f}")


if __name__ == "__main__":
    main()
