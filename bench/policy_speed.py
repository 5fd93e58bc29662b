"""Chunked diffusion actor speed: train step and batch-1 inference (DDIM-8 vs DDPM-100).

For each preset and image size: the train step (loss forward + backward + AdamW step, batch 64)
and the time to sample one chunk at batch 1 with DDIM 8 steps and with DDPM 100 steps, measured
in one run; prints a table and the DDPM/DDIM ratio. The train step is timed in float32 and in
bfloat16 autocast (``VideoGuidedTrainer(precision="bf16")``), alternating; the table gives both
and their ratio. (bench/replay_sample.py gives the buffer's
sample() time to set beside the train step.)

    python bench/policy_speed.py [--presets small paper] [--sizes 64 128] [--threads 2]
    python bench/policy_speed.py --goal-recipes none shift+blur+noise 32 32,shift+blur+noise --presets small --sizes 64

``--goal-recipes``: instead, the fp32 train step with each goal pathway recipe (``none``: the
paper's; a ``policy.goal_augment`` value; an int: ``policy.goal_size``; both joined by a comma),
timed in turn in the same loop, and each one's ratio to the first recipe's.

``--compile``: instead, the train step of the small preset's goal pathway (``goal_size`` 32 at 64 px,
``shift+blur+noise``) eager and with ``train.compile`` (``acceleration.compile_networks``: the actor's
encoders and UNet compiled in place), alternating in one loop after the compiled one's first steps; prints
the compile time (its first two steps) and the compiled/eager ratio. Inductor caches what it compiled
(``/tmp/torchinductor_<user>``), so a second run compiles faster::

    python bench/policy_speed.py --compile --presets small --sizes 64 --threads 1
"""

from __future__ import annotations

from _timing import median_seconds  # bench/ is on sys.path when a bench runs as a script

import argparse
import time

import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_vg.acceleration import autocast, compile_networks, resolve_autocast_dtype
from torchrl_vg.modules import ChunkedDiffusionActor, GoalAugmentation
from torchrl_vg.objectives import ChunkedDiffusionLoss


def random_batch(batch: int, size: int) -> TensorDict:
    """A train batch of random uint8 images and chunks (what the replay gives, minus the relabelling)."""
    return TensorDict(
        {
            "pixels": torch.randint(0, 256, (batch, 3, size, size), dtype=torch.uint8),
            "goal_pixels": torch.randint(0, 256, (batch, 3, size, size), dtype=torch.uint8),
            "action_chunk": torch.rand(batch, 16, 4) * 2 - 1,
        },
        [batch],
    )


def goal_recipe(recipe: str) -> tuple[int | None, str]:
    """``(goal_size, goal_augment)`` of a ``--goal-recipes`` word, e.g. ``32,shift+blur+noise``."""
    size, augment = None, "none"
    for part in recipe.split(","):
        if part.isdigit():
            size = int(part)
        else:
            augment = part
    return size, augment


def goal_recipes(args, spec: Bounded) -> None:
    """The train step of each goal pathway recipe, interleaved in one loop, and its ratio to the first."""
    print(f"{'preset':>6} {'size':>5} {'recipe':>24} {'train s':>8} {'ratio':>6}")
    for preset in args.presets:
        for size in args.sizes:
            batch, steps = random_batch(args.batch, size), {}
            for recipe in args.goal_recipes:
                goal_size, augment = goal_recipe(recipe)
                actor = ChunkedDiffusionActor(spec, image_size=size, preset=preset, goal_size=goal_size)
                loss_fn = ChunkedDiffusionLoss(actor, goal_augment=GoalAugmentation(augment))
                opt = torch.optim.AdamW(actor.parameters(), lr=1e-4)

                def step(loss_fn=loss_fn, opt=opt):
                    loss = loss_fn(batch)["loss_diffusion"]
                    opt.zero_grad()
                    loss.backward()
                    opt.step()

                steps[recipe] = step
            times = {recipe: [] for recipe in steps}
            for _ in range(args.repeats):
                for recipe, step in steps.items():
                    times[recipe].append(median_seconds(step, 1))
            base = min(times[args.goal_recipes[0]])
            for recipe, t in times.items():
                print(f"{preset:>6} {size:>5} {recipe:>24} {min(t):>8.3f} {min(t) / base:>6.2f}")




def compiled_vs_eager(args, spec: Bounded) -> None:
    """The train step eager and compiled (``train.compile``), interleaved, with the compile time."""
    dtype = resolve_autocast_dtype("auto")  # what train.precision=auto runs on this CPU
    print(f"precision={dtype or 'fp32'}")
    print(f"{'preset':>6} {'size':>5} {'eager s':>8} {'compiled s':>11} {'ratio':>6} {'compile s':>10}")
    for preset in args.presets:
        for size in args.sizes:
            batch, steps, compile_s = random_batch(args.batch, size), {}, 0.0
            for name in ("eager", "compiled"):
                torch.manual_seed(0)
                actor = ChunkedDiffusionActor(spec, image_size=size, preset=preset, goal_size=32 if size > 32 else None)
                loss_fn = ChunkedDiffusionLoss(actor, goal_augment=GoalAugmentation("shift+blur+noise"))
                opt = torch.optim.AdamW(actor.parameters(), lr=1e-4)

                def step(loss_fn=loss_fn, opt=opt):
                    with autocast("cpu", dtype):
                        loss = loss_fn(batch)["loss_diffusion"]
                    opt.zero_grad()
                    loss.backward()
                    opt.step()

                if name == "compiled":
                    compile_networks(actor)
                    tic = time.perf_counter()
                    step(), step()  # the forward and the backward graphs compile at the first calls
                    compile_s = time.perf_counter() - tic
                steps[name] = step
            times = {name: [] for name in steps}
            for _ in range(args.repeats):
                for name, step in steps.items():
                    times[name].append(median_seconds(step, 2))
            eager, compiled = min(times["eager"]), min(times["compiled"])
            print(f"{preset:>6} {size:>5} {eager:>8.3f} {compiled:>11.3f} {compiled / eager:>6.2f} {compile_s:>10.0f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--presets", nargs="+", default=["small", "paper"])
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--goal-recipes", nargs="+", default=None, help="compare goal pathway recipes instead (see above)")
    parser.add_argument("--compile", action="store_true", help="compare the eager and the compiled train step instead (see above)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    spec = Bounded(-1.0, 1.0, shape=(4,))
    print(f"threads={args.threads} batch={args.batch} horizon=16 action_dim=4")
    if args.goal_recipes:
        return goal_recipes(args, spec)
    if args.compile:
        return compiled_vs_eager(args, spec)
    print(f"{'preset':>6} {'size':>5} {'params':>8} {'train s':>8} {'bf16 s':>7} {'fp32/bf16':>9} {'DDIM-8 ms':>10} {'DDPM-100 ms':>12} {'DDPM/DDIM':>10}")
    for preset in args.presets:
        for size in args.sizes:
            actor = ChunkedDiffusionActor(spec, image_size=size, preset=preset, num_inference_steps=8)
            loss_fn = ChunkedDiffusionLoss(actor)
            opt = torch.optim.AdamW(actor.parameters(), lr=1e-4)
            batch = random_batch(args.batch, size)

            def train_step(dtype=None):
                with autocast("cpu", dtype):
                    loss = loss_fn(batch)["loss_diffusion"]
                opt.zero_grad()
                loss.backward()
                opt.step()

            times: dict = {None: [], torch.bfloat16: []}
            for _ in range(args.repeats):
                for dtype in times:
                    times[dtype].append(median_seconds(lambda: train_step(dtype), 1))
            train, bf16 = min(times[None]), min(times[torch.bfloat16])
            pix, goal = batch["pixels"][:1], batch["goal_pixels"][:1]
            ddim = median_seconds(lambda: actor.sample_chunk(pix, goal, num_inference_steps=8), args.repeats * 4, warmup=3)
            ddpm_actor = ChunkedDiffusionActor(spec, image_size=size, preset=preset, scheduler="ddpm", num_inference_steps=100)
            ddpm_actor.load_state_dict(actor.state_dict())
            ddpm = median_seconds(lambda: ddpm_actor.sample_chunk(pix, goal), max(args.repeats // 2, 2))
            params = sum(p.numel() for p in actor.parameters()) / 1e6
            print(f"{preset:>6} {size:>5} {params:>7.1f}M {train:>8.3f} {bf16:>7.3f} {train / bf16:>9.2f} {ddim * 1e3:>10.1f} {ddpm * 1e3:>12.1f} {ddpm / ddim:>10.1f}")


if __name__ == "__main__":
    main()
