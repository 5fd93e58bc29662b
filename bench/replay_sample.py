"""HindsightReplayBuffer.sample() speed and memory, beside a plain TorchRL slice buffer.

Fills the buffer with 500 episodes of 120 steps (synthetic uint8 frames), then times sample() at
batch 64 for 64x64 and 128x128, side by side with a TensorDictReplayBuffer + SliceSampler over one
storage holding the same frames (which reads h + 1 images per slice), and prints bytes per stored
frame against 3*H*W. The policy's train step, for the "<= 10 % of a train step" figure, is timed
by bench/policy_speed.py once the policy exists.

    python bench/replay_sample.py [--episodes 500] [--sizes 64 128]
"""

from __future__ import annotations

from _timing import median_seconds  # bench/ is on sys.path when a bench runs as a script

import argparse

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, SliceSampler, TensorDictReplayBuffer

from torchrl_vg.data import HindsightReplayBuffer


def episode(length: int, size: int, uid: int) -> TensorDict:
    frames = torch.randint(0, 256, (length + 1, 3, size, size), dtype=torch.uint8)
    done = torch.zeros(length, 1, dtype=torch.bool)
    done[-1] = True
    return TensorDict(
        {"pixels": frames[:-1], "action": torch.rand(length, 4), ("next", "pixels"): frames[1:], ("next", "done"): done,
         "episode": torch.full((length,), uid)},
        [length],
    )




def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--steps", type=int, default=120)
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--horizon", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    torch.set_num_threads(2)
    print(f"episodes={args.episodes} x {args.steps} steps, batch={args.batch}, horizon={args.horizon}")
    print(f"{'size':>5} {'ours ms':>8} {'plain slice ms':>15} {'plain/ours':>11} {'bytes/frame':>12} {'/ 3HW':>7}")
    for size in args.sizes:
        rb = HindsightReplayBuffer(args.episodes, horizon=args.horizon, batch_size=args.batch, max_episode_steps=args.steps, seed=0)
        one = episode(args.steps, size, 0)
        for uid in range(args.episodes):
            one["pixels"][0, 0, 0, 0] = uid % 256  # distinct episodes, cheap to make
            rb.extend(one)
        ours = median_seconds(rb.sample, args.repeats)
        stats = rb.stats()["pools"]["all"]
        per_frame = stats["bytes_per_frame"]
        del rb

        n = args.episodes * args.steps
        plain = TensorDictReplayBuffer(
            storage=LazyTensorStorage(n),
            sampler=SliceSampler(slice_len=args.horizon + 1, traj_key="episode", strict_length=True, cache_values=True),
            batch_size=args.batch * (args.horizon + 1),
        )
        for uid in range(args.episodes):
            one["episode"].fill_(uid)
            plain.extend(one.exclude("next"))

        def plain_sample():
            batch = plain.sample().view(args.batch, args.horizon + 1)
            return batch["pixels"][:, 0], batch["pixels"][:, -1], batch["action"][:, :-1]

        base = median_seconds(plain_sample, max(args.repeats // 3, 3))
        del plain
        print(f"{size:>5} {ours * 1e3:>8.2f} {base * 1e3:>15.2f} {base / ours:>11.1f} {per_frame:>12d} {per_frame / (3 * size * size):>7.4f}")


if __name__ == "__main__":
    main()
