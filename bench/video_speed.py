"""Video model sampling speed: generated plans per second for the small and avdc presets.

For each preset, batch size and number of DDIM steps, prints plans (samples) per second. Plans of
the small preset are timed end to end; for the 201M-parameter avdc preset a 100-step plan takes
tens of minutes on this CPU, so its figures are extrapolated from timed denoiser passes
(steps x pass time; the small preset's two columns show how close that extrapolation is).

    python bench/video_speed.py [--presets small avdc] [--steps 10 25 100] [--batches 1 8] [--threads 2]
"""

from __future__ import annotations

from _timing import median_seconds  # bench/ is on sys.path when a bench runs as a script

import argparse

import torch

from torchrl_vg.video import AVDCVideoModel
from torchrl_vg.video.avdc_video_model import PRESETS

SIZES = {"small": 64, "avdc": 128}




def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--presets", nargs="+", default=["small", "avdc"])
    parser.add_argument("--steps", type=int, nargs="+", default=[10, 25, 100])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 8])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"threads={args.threads}, 7 frames per plan")
    print(f"{'preset':>6} {'size':>5} {'batch':>5} {'steps':>5} {'pass s':>8} {'plans/s (extrap.)':>18} {'plans/s (timed)':>16}")
    for preset in args.presets:
        size = SIZES[preset]
        dim = PRESETS[preset].text_dim
        model = AVDCVideoModel(preset, image_size=size, text_encoder=lambda texts, d=dim: torch.zeros(len(texts), 1, d)).eval()
        for batch in args.batches:
            x = torch.randn(batch, 3 * 8, size, size)
            t = torch.full((batch,), 50)
            text = torch.zeros(batch, 1, dim)
            with torch.no_grad():
                per_pass = median_seconds(lambda: model.net(x, t, text), 1 if preset == "avdc" else args.repeats)
            start = torch.zeros(batch, 3, size, size, dtype=torch.uint8)
            for steps in args.steps:
                timed = ""
                if preset != "avdc":
                    seconds = median_seconds(lambda: model.generate(start, ["open the door"] * batch, num_inference_steps=steps), 1)
                    timed = f"{batch / seconds:.3f}"
                print(f"{preset:>6} {size:>5} {batch:>5} {steps:>5} {per_pass:>8.3f} {batch / (steps * per_pass):>18.4f} {timed:>16}")


if __name__ == "__main__":
    main()
