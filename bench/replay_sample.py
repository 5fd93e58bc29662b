"""HindsightReplayBuffer.sample() speed and memory, beside a plain TorchRL slice buffer.

Fills the buffer with 500 episodes of 120 steps (synthetic uint8 frames), then times sample() at
batch 64 for 64x64 and 128x128, one pool and two pools (random_fraction=0.3, half the episodes in
each), side by side with a TensorDictReplayBuffer + SliceSampler over one storage holding the same
frames (which reads h + 1 images per slice), and prints bytes per stored frame against 3*H*W.
``--against FILE`` times another HindsightReplayBuffer (a module file, e.g. a copy of the class
before a change) in turns with this one, on the same episodes. The policy's train step, for the
"<= 10 % of a train step" figure, is timed by bench/policy_speed.py.

    python bench/replay_sample.py [--episodes 500] [--sizes 64 128] [--against /tmp/old_hrb.py] [--threads 1]
"""

from __future__ import annotations

from _timing import median_seconds  # bench/ is on sys.path when a bench runs as a script

import argparse
import importlib.util
import statistics
import time
from collections.abc import Callable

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


def in_turns(fns: list[Callable[[], object]], repeats: int) -> list[float]:
    """Median wall time of each function, called in turns (each round in the reverse order of the
    last) so that the machine's load and the caches hit all alike."""
    for fn in fns:
        fn()
    times: list[list[float]] = [[] for _ in fns]
    for round_ in range(repeats):
        turns = list(zip(fns, times))
        for fn, spent in turns if round_ % 2 == 0 else reversed(turns):
            start = time.perf_counter()
            fn()
            spent.append(time.perf_counter() - start)
    return [statistics.median(t) for t in times]


def filled(cls, args, one: TensorDict, two_pools: bool):
    if two_pools:
        half = args.episodes // 2
        rb = cls({"random": half, "video": half}, horizon=args.horizon, batch_size=args.batch, random_fraction=0.3,
                 max_episode_steps=args.steps, seed=0)
        sources = ["random", "video"] * half
    else:
        rb = cls(args.episodes, horizon=args.horizon, batch_size=args.batch, max_episode_steps=args.steps, seed=0)
        sources = [None] * args.episodes
    for uid, source in enumerate(sources):
        one["pixels"][0, 0, 0, 0] = uid % 256  # distinct episodes, cheap to make
        rb.extend(one, **({"source": source} if source else {}))
    return rb


def plain_slice_ms(args, one: TensorDict) -> float:
    plain = TensorDictReplayBuffer(
        storage=LazyTensorStorage(args.episodes * args.steps),
        sampler=SliceSampler(slice_len=args.horizon + 1, traj_key="episode", strict_length=True, cache_values=True),
        batch_size=args.batch * (args.horizon + 1),
    )
    for uid in range(args.episodes):
        one["episode"].fill_(uid)
        plain.extend(one.exclude("next"))

    def plain_sample():
        batch = plain.sample().view(args.batch, args.horizon + 1)
        return batch["pixels"][:, 0], batch["pixels"][:, -1], batch["action"][:, :-1]

    return median_seconds(plain_sample, max(args.repeats // 3, 3)) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--steps", type=int, default=120)
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--horizon", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--against", default=None, help="a module file whose HindsightReplayBuffer is timed in turns with ours")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (1 beside other jobs: OpenMP waits for its slowest thread)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    against = None
    if args.against:
        spec = importlib.util.spec_from_file_location("against_replay_buffer", args.against)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        against = module.HindsightReplayBuffer
    print(f"episodes={args.episodes} x {args.steps} steps, batch={args.batch}, horizon={args.horizon}, threads={args.threads}"
          + (f", against {args.against}" if against else ""))
    print(f"{'size':>5} {'pools':>5} {'ours ms':>8} {'against ms':>11} {'ours/against':>13} {'plain slice ms':>15} "
          f"{'plain/ours':>11} {'bytes/frame':>12} {'/ 3HW':>7}")
    for size in args.sizes:
        one = episode(args.steps, size, 0)
        for two_pools in (False, True):
            rb = filled(HindsightReplayBuffer, args, one, two_pools)
            stats = rb.stats()["pools"]
            per_frame = next(iter(stats.values()))["bytes_per_frame"]
            if against is None:
                ours, theirs = median_seconds(rb.sample, args.repeats), None
            else:
                other = filled(against, args, one, two_pools)
                ours, theirs = in_turns([rb.sample, other.sample], args.repeats)
                del other
            del rb
            base = plain_slice_ms(args, one) if not two_pools else None
            print(f"{size:>5} {2 if two_pools else 1:>5} {ours * 1e3:>8.2f} "
                  f"{'-' if theirs is None else f'{theirs * 1e3:.2f}':>11} {'-' if theirs is None else f'{ours / theirs:.2f}':>13} "
                  f"{'-' if base is None else f'{base:.2f}':>15} {'-' if base is None else f'{base / (ours * 1e3):.1f}':>11} "
                  f"{per_frame:>12d} {per_frame / (3 * size * size):>7.4f}")


if __name__ == "__main__":
    main()
