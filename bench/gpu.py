"""The paper-scale pieces on a GPU, and what a paper run would cost there (one script, a few minutes).

    python bench/gpu.py [--out runs/gpu.json] [--repeats 10]     # on a CUDA machine
    python bench/gpu.py --smoke                                   # tiny sizes, on the CPU when there is no CUDA (the tests)

On CUDA it measures, each as the median of ``--repeats`` timed calls after warm-up (CUDA synchronised):

- the ``paper``-preset policy update (two ResNet18 encoders + the 1024-wide 1D UNet, 128x128, batch 64):
  fp32, and mixed precision (bf16 autocast where the GPU has it, else fp16 autocast with a GradScaler);
- DDIM-8 chunk sampling at batch 1 (one policy call in an env);
- the ``avdc`` video model (201M parameters, 7 frames at 128x128): a train step at batch 8 (fp32 and
  mixed), and a 10-DDIM-step plan at batch 1 and 8;

then projects the GPU hours of a paper run from them: (N_r + N) policy updates, the video model's
training (``--video-steps``, AVDC's 60k), and the evaluations' policy calls and plans (``--evals``
evaluations of 25 episodes x 336 steps, a policy call every 8 steps, a plan every 7 x 40 steps). Env
stepping runs on CPU cores and is not in the projection. Writes everything to ``--out`` (JSON).

Without CUDA it says so and exits 0; ``--smoke`` then runs the same code at tiny sizes on the CPU so that
the script is known to run to the end (its figures are not GPU figures).
"""

from __future__ import annotations

from _timing import median_seconds  # bench/ is on sys.path when a bench runs as a script
from policy_speed import random_batch

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import torch
from torchrl.data import Bounded

from torchrl_vg.acceleration import autocast, grad_scaler, resolve_autocast_dtype
from torchrl_vg.modules import PRESETS as POLICY_PRESETS
from torchrl_vg.modules import ChunkedDiffusionActor
from torchrl_vg.objectives import ChunkedDiffusionLoss
from torchrl_vg.video import AVDCVideoModel
from torchrl_vg.video.avdc_video_model import preset_config


def timed(fn, device: torch.device, repeats: int) -> float:
    """Median seconds of ``fn()`` with the device synchronised around each call."""
    def call():
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
    return median_seconds(call, repeats, warmup=2)


def mixed_dtype(device: torch.device) -> torch.dtype | None:
    """bf16 where the GPU has it, else fp16 (with a GradScaler); on a CPU, bf16 (the smoke run)."""
    return resolve_autocast_dtype("auto", device) if device.type == "cuda" else torch.bfloat16


def train_step_fn(module, params, loss_of, device: torch.device, dtype: torch.dtype | None):
    """One optimiser step of ``loss_of()`` under ``dtype`` autocast (fp16 with a GradScaler)."""
    opt = torch.optim.AdamW(params, lr=1e-4)
    scaler = grad_scaler(device, dtype)  # the trainer's: enabled for fp16 only

    def step():
        with autocast(device, dtype):
            loss = loss_of()
        opt.zero_grad(set_to_none=True)
        scaler.scale(loss).backward()
        scaler.step(opt)
        scaler.update()
    return step


def bench_policy(args, device: torch.device) -> dict:
    size, batch = (32, 8) if args.smoke else (128, 64)
    preset = dataclasses.replace(POLICY_PRESETS["small"], down_dims=(32, 64)) if args.smoke else "paper"
    actor = ChunkedDiffusionActor(Bounded(-1.0, 1.0, shape=(4,)), image_size=size, preset=preset).to(device)
    loss_fn = ChunkedDiffusionLoss(actor)
    data = random_batch(batch, size).to(device)
    out = {"params_M": sum(p.numel() for p in actor.parameters()) / 1e6, "image_size": size, "batch": batch}
    for name, dtype in (("fp32", None), ("mixed", mixed_dtype(device))):
        step = train_step_fn(actor, actor.parameters(), lambda: loss_fn(data)["loss_diffusion"], device, dtype)
        out[f"update_s_{name}"] = timed(step, device, args.repeats)
    out["mixed_dtype"] = str(mixed_dtype(device)).removeprefix("torch.")
    one = data[:1]
    out["ddim8_batch1_s"] = timed(lambda: actor.sample_chunk(one["pixels"], one["goal_pixels"], num_inference_steps=8), device, args.repeats)
    return out


def bench_video(args, device: torch.device) -> dict:
    size, frames, preset = (16, 2, "tiny") if args.smoke else (128, 7, "avdc")
    text = lambda tasks: torch.zeros(len(tasks), 1, 384)  # noqa: E731 - MiniLM's width; the text encoder is not what is timed
    model = AVDCVideoModel(preset_config(preset), image_size=size, num_frames=frames, text_encoder=text, num_inference_steps=10).to(device)
    out = {"params_M": sum(p.numel() for p in model.parameters()) / 1e6, "image_size": size, "num_frames": frames}
    clips = torch.randint(0, 256, (8, frames, 3, size, size), dtype=torch.uint8, device=device)
    start = torch.randint(0, 256, (8, 3, size, size), dtype=torch.uint8, device=device)
    tasks = ["open the door"] * 8
    model.train()
    for name, dtype in (("fp32", None), ("mixed", mixed_dtype(device))):
        model.precision = "fp32"  # the step's own autocast decides
        step = train_step_fn(model, model.parameters(), lambda: model.loss(clips, start, tasks), device, dtype)
        out[f"train_step_batch8_s_{name}"] = timed(step, device, max(args.repeats // 2, 2))
    model.eval()
    model.precision = "auto"
    for b in (1, 8):
        out[f"plan10_batch{b}_s"] = timed(lambda b=b: model.generate(start[:b].cpu(), tasks[:b]), device, max(args.repeats // 2, 2))
    return out


def project(policy: dict, video: dict, args) -> dict:
    """GPU hours of a paper run from the measured times (mixed precision; env stepping not included)."""
    updates = args.warm_start + args.iterations
    calls = args.evals * 25 * 336 / 8  # a policy call every 8 executed actions
    plans = args.evals * 25 * 336 / (7 * 40)  # a plan, then a replan after its 7 frames x 40 steps
    hours = {
        "policy_updates": updates * policy["update_s_mixed"] / 3600,
        "video_model_training": args.video_steps * video["train_step_batch8_s_mixed"] / 3600,
        "evaluation_policy_calls": calls * policy["ddim8_batch1_s"] / 3600,
        "evaluation_plans": plans * video["plan10_batch1_s"] / 3600,
    }
    hours["total"] = sum(hours.values())
    return {"updates": updates, "video_steps": args.video_steps, "evaluations": args.evals, "gpu_hours": hours}


def main(argv: list[str]) -> dict | None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("runs/gpu.json"))
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--smoke", action="store_true", help="tiny sizes (on the CPU without CUDA): the script runs to the end")
    parser.add_argument("--warm-start", type=int, default=10_000, help="N_r warm-start updates of the projected run")
    parser.add_argument("--iterations", type=int, default=200_000, help="N iterations of the projected run")
    parser.add_argument("--video-steps", type=int, default=60_000, help="video model train steps of the projected run (AVDC: 60k)")
    parser.add_argument("--evals", type=int, default=20, help="evaluations of the projected run (every 10k of 200k iterations)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats {args.repeats}: must be >= 1")
    cuda = torch.cuda.is_available()
    if not cuda:
        print("no CUDA device here: nothing to measure on a GPU" + ("; --smoke: tiny sizes on the CPU" if args.smoke else " (exit 0)"))
        if not args.smoke:
            return None
    device = torch.device("cuda" if cuda else "cpu")
    name = torch.cuda.get_device_name(device) if cuda else "cpu"
    print(f"device: {name}{' (smoke sizes)' if args.smoke else ''}")
    policy = bench_policy(args, device)
    print(f"policy ({policy['params_M']:.1f}M, {policy['image_size']} px, batch {policy['batch']}): update fp32 {policy['update_s_fp32']:.4f} s, "
          f"{policy['mixed_dtype']} {policy['update_s_mixed']:.4f} s (x{policy['update_s_fp32'] / policy['update_s_mixed']:.2f}); "
          f"DDIM-8 chunk at batch 1 {1e3 * policy['ddim8_batch1_s']:.1f} ms")
    video = bench_video(args, device)
    print(f"video model ({video['params_M']:.0f}M, {video['num_frames']} x {video['image_size']} px): train step of 8 clips fp32 "
          f"{video['train_step_batch8_s_fp32']:.3f} s, mixed {video['train_step_batch8_s_mixed']:.3f} s; 10-step plan batch 1 "
          f"{video['plan10_batch1_s']:.3f} s, batch 8 {video['plan10_batch8_s']:.3f} s")
    projection = project(policy, video, args)
    h = projection["gpu_hours"]
    print(f"a paper run ({projection['updates']} updates, {args.video_steps} video steps, {args.evals} evaluations): "
          + ", ".join(f"{k} {v:.2f} h" for k, v in h.items()) + " (env stepping on CPU cores not included)")
    result = {"device": name, "smoke": args.smoke, "torch": torch.__version__, "policy": policy, "video": video, "projection": projection}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"written: {args.out.resolve()}")
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
