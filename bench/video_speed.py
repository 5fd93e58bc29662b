"""Video model sampling speed: generated plans per second for the small and avdc presets.

For each preset, batch size and number of DDIM steps, prints plans (samples) per second. Plans of
the small preset are timed end to end; for the 201M-parameter avdc preset a 100-step plan takes
tens of minutes on this CPU, so its figures are extrapolated from timed denoiser passes
(steps x pass time; the small preset's two columns show how close that extrapolation is).

    python bench/video_speed.py [--presets small small_p2 avdc nearest edit] [--steps 10 25 100] [--batches 1 8] [--threads 2] [--precision auto]

``nearest`` times :class:`~torchrl_vg.video.NearestDemoVideoModel` (retrieval, no denoising steps)
over an index the size of the door-open demos of the ``small`` recipe (200 demos of 86 frames, 64x64).
``edit`` times :class:`~torchrl_vg.video.RetrievalEditVideoModel` (that retrieval, then ``small_p2``
denoising its plan for ``round(steps * 0.2)`` of ``steps`` DDIM steps) beside ``small_p2`` sampling
from noise, alternating the two, and prints their ratio.
    python bench/video_speed.py --train [--threads 1]   # a small-preset train step: ours vs transposing convs

``--train`` times one training step (loss and backward, 8 clips of 7 frames at 64x64) of the small
preset with the library's factorised convolution (applied to ``[B, C, F, H, W]`` directly) and with
the straightforward version that transposes frames into the batch and pixels into the batch around
its Conv2d and Conv1d, alternating the two in one run; prints both and their ratio; then the same
step of ``small_p2`` (the UNet on 2x2 pixel patches, twice as wide) and its speed relative to small's
(all three in float32), then ``small_p2``'s step in bfloat16 autocast beside float32, alternating;
``--compile`` adds the bfloat16 step after ``torch.compile`` (the compile itself, minutes, is printed
apart).

    python bench/video_speed.py --train --compile [--threads 2]
"""

from __future__ import annotations

from _timing import median_seconds  # bench/ is on sys.path when a bench runs as a script

import argparse
import time

import torch
import torch.nn.functional as F

from torchrl_vg.data.demos import ExpertEpisode
from torchrl_vg.video import AVDCVideoModel, NearestDemoVideoModel, RetrievalEditVideoModel
from torchrl_vg.video import avdc_unet
from torchrl_vg.video.avdc_video_model import PRESETS

SIZES = {"small": 64, "small_p2": 64, "avdc": 128}


def transposing_conv_forward(self: avdc_unet.Conv3d, x: torch.Tensor) -> torch.Tensor:
    """The same convolution through transposes: frames into the batch for the Conv2d, then pixels
    into the batch for the temporal Conv1d (the reference for ``--train``)."""
    b, c, f, h, w = x.shape
    x = self.spatial_conv(x.transpose(1, 2).reshape(b * f, c, h, w))
    c, h, w = x.shape[1:]
    x = x.reshape(b, f, c, h, w).transpose(1, 2)
    if self.temporal_conv is None:
        return x
    t = self.temporal_conv(F.pad(x.permute(0, 3, 4, 1, 2).reshape(b * h * w, c, f), (1, 1)))
    return t.reshape(b, h, w, c, f).permute(0, 3, 4, 1, 2)


def bench_train_step(repeats: int, compile: bool = False) -> None:
    model = AVDCVideoModel("small", image_size=64, text_encoder=lambda texts: torch.zeros(len(texts), 1, 384), precision="fp32")
    frames = torch.randint(0, 256, (8, 7, 3, 64, 64), dtype=torch.uint8)
    start = torch.randint(0, 256, (8, 3, 64, 64), dtype=torch.uint8)
    ours = avdc_unet.Conv3d.forward
    times: dict[str, list[float]] = {"ours": [], "transposing": []}
    try:
        for _ in range(repeats):
            for name, forward in (("ours", ours), ("transposing", transposing_conv_forward)):
                avdc_unet.Conv3d.forward = forward
                times[name].append(median_seconds(lambda: model.loss(frames, start, ["open the door"] * 8).backward(), 1))
    finally:
        avdc_unet.Conv3d.forward = ours
    a, b = min(times["ours"]), min(times["transposing"])
    print(f"small-preset train step (8 clips x 7 frames, 64x64): ours {a:.3f} s, transposing {b:.3f} s, speed-up {b / a:.2f}x")
    patched = AVDCVideoModel("small_p2", image_size=64, text_encoder=lambda texts: torch.zeros(len(texts), 1, 384), precision="fp32")
    step = lambda: patched.loss(frames, start, ["open the door"] * 8).backward()  # noqa: E731
    p = min(median_seconds(step, 1) for _ in range(repeats))
    sizes = ", ".join(f"{n} {sum(q.numel() for q in m.parameters()) / 1e6:.1f}M" for n, m in (("small", model), ("small_p2", patched)))
    print(f"small_p2 train step (2x2 patches, twice as wide; {sizes} parameters): {p:.3f} s, {a / p:.2f}x the speed of small's")
    by_precision: dict[str, list[float]] = {"fp32": [], "bf16": []}
    for _ in range(repeats):
        for precision in by_precision:
            patched.precision = precision
            by_precision[precision].append(median_seconds(step, 1))
    f32, b16 = min(by_precision["fp32"]), min(by_precision["bf16"])
    print(f"small_p2 train step in bf16 autocast: {b16:.3f} s vs fp32 {f32:.3f} s, speed-up {f32 / b16:.2f}x")
    if compile:
        patched.precision = "bf16"
        patched.net.compile()
        tic = time.perf_counter()
        step()
        compile_s = time.perf_counter() - tic
        c = min(median_seconds(step, 1) for _ in range(repeats))
        print(f"small_p2 train step in bf16, compiled (first call {compile_s:.0f} s): {c:.3f} s, {f32 / c:.2f}x fp32's, {b16 / c:.2f}x eager bf16's")


def _random_retrieval(gen: torch.Generator, n_demos: int = 200, length: int = 86, size: int = 64) -> NearestDemoVideoModel:
    """A retrieval model over an index the size of the ``small`` recipe's door-open demos."""
    return NearestDemoVideoModel([ExpertEpisode(torch.randint(0, 256, (length, 3, size, size), dtype=torch.uint8, generator=gen), "t", "open the door")
                                  for _ in range(n_demos)])


def bench_nearest(batches: list[int], size: int = 64) -> None:
    gen = torch.Generator().manual_seed(0)
    model = _random_retrieval(gen, size=size)
    for batch in batches:
        start = torch.randint(0, 256, (batch, 3, size, size), dtype=torch.uint8, generator=gen)
        seconds = median_seconds(lambda: model.generate(start, ["open the door"] * batch), 3)
        print(f"{'nearest':>6} {size:>5} {batch:>5} {'-':>5} {seconds / batch:>8.3f} {'':>18} {batch / seconds:>16.3f}")


def bench_edit(batches: list[int], steps_list: list[int], precision: str, repeats: int, strength: float = 0.2, size: int = 64) -> None:
    gen = torch.Generator().manual_seed(0)
    model = AVDCVideoModel("small_p2", image_size=size, text_encoder=lambda texts: torch.zeros(len(texts), 1, 384), precision=precision).eval()
    planner = RetrievalEditVideoModel(model, _random_retrieval(gen, size=size), strength=strength)
    for batch in batches:
        start = torch.randint(0, 256, (batch, 3, size, size), dtype=torch.uint8, generator=gen)
        for steps in steps_list:
            planner.num_inference_steps = steps
            times: dict[str, list[float]] = {"edit": [], "noise": []}
            for _ in range(repeats):
                times["edit"].append(median_seconds(lambda: planner.generate(start, ["open the door"] * batch), 1))
                times["noise"].append(median_seconds(lambda: model.generate(start, ["open the door"] * batch, num_inference_steps=steps), 1))
            edit, noise = min(times["edit"]), min(times["noise"])
            print(f"{'edit':>6} {size:>5} {batch:>5} {steps:>5} {'-':>8} {'':>18} {batch / edit:>16.3f}"
                  f"   (strength {strength:g}: {max(1, round(steps * strength))} steps + retrieval; small_p2 from noise {batch / noise:.3f}/s,"
                  f" edit {noise / edit:.2f}x its speed)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--presets", nargs="+", default=["small", "avdc"])
    parser.add_argument("--steps", type=int, nargs="+", default=[10, 25, 100])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 8])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--train", action="store_true", help="time a train step of small (two conv layouts) and small_p2 instead")
    parser.add_argument("--precision", default="auto", help="sampling table: auto | bf16 | fp32 (AVDCVideoModel precision=)")
    parser.add_argument("--compile", action="store_true", help="with --train: also time small_p2's bf16 step after torch.compile")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.train:
        bench_train_step(args.repeats, compile=args.compile)
        return
    print(f"threads={args.threads}, precision={args.precision}, 7 frames per plan")
    print(f"{'preset':>6} {'size':>5} {'batch':>5} {'steps':>5} {'pass s':>8} {'plans/s (extrap.)':>18} {'plans/s (timed)':>16}")
    for preset in args.presets:
        if preset == "nearest":
            bench_nearest(args.batches)
            continue
        if preset == "edit":
            bench_edit(args.batches, args.steps, args.precision, args.repeats)
            continue
        size = SIZES[preset]
        dim = PRESETS[preset].text_dim
        model = AVDCVideoModel(preset, image_size=size, text_encoder=lambda texts, d=dim: torch.zeros(len(texts), 1, d), precision=args.precision).eval()
        for batch in args.batches:
            x = torch.randn(batch, 3 * 8, size, size)
            t = torch.full((batch,), 50)
            text = torch.zeros(batch, 1, dim)
            with torch.no_grad():
                per_pass = median_seconds(lambda: model._denoise(x[:, :-3], x[:, -3:], t, text), 1 if preset == "avdc" else args.repeats)
            start = torch.zeros(batch, 3, size, size, dtype=torch.uint8)
            for steps in args.steps:
                timed = ""
                if preset != "avdc":
                    seconds = median_seconds(lambda: model.generate(start, ["open the door"] * batch, num_inference_steps=steps), 1)
                    timed = f"{batch / seconds:.3f}"
                print(f"{preset:>6} {size:>5} {batch:>5} {steps:>5} {per_pass:>8.3f} {batch / (steps * per_pass):>18.4f} {timed:>16}")


if __name__ == "__main__":
    main()
