"""Fine-tune a local diffusers image-to-video pipeline on action-free expert demos, then plan with it.

    python examples/finetune_video_pipeline.py run.pipeline=<folder> [section.key=value ...]
    python examples/metaworld_door_open.py video=diffusers:runs/video_pipeline_door_open video.model_size=<model.pipeline_size>

Loads the pipeline from a folder (its ``save_pretrained``; nothing is downloaded) in float32, records (or loads) the
demos' frames, fine-tunes the whole denoiser on clips of them (``finetune_diffusers_video_model``: the VAE and the
image / text encoders frozen) for ``train.steps`` steps or ``train.minutes``, and saves the tuned pipeline to
``run.out_dir`` with ``finetune.json`` (steps, loss, seconds, the options). StableVideoDiffusionPipeline and
LTXImageToVideoPipeline are supported; others are refused in one line. Plan at the size it was tuned at
(``video.model_size``: a saved pipeline plans at its own default size otherwise).
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

import torch

import torchrl_vg

torchrl_vg.setup_headless()  # MUJOCO_GL (egl unless set) before anything imports mujoco
from torchrl_vg.acceleration import resolve_device
from torchrl_vg.config import load_config
from torchrl_vg.data import load_expert_episodes, record_expert_episodes
from torchrl_vg.video import DiffusersVideoModel
from torchrl_vg.video.diffusers_video_model import finetune_diffusers_video_model

log = logging.getLogger("finetune_video_pipeline")
CONFIG = Path(__file__).resolve().parent.parent / "configs" / "finetune_video_pipeline.yaml"


def main(argv: list[str]) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    cfg = load_config(CONFIG, argv)
    r, d, m, t = cfg["run"], cfg["demos"], cfg["model"], cfg["train"]
    if not r["pipeline"]:
        raise ValueError("run.pipeline is not set: give run.pipeline=<a folder a diffusers pipeline's save_pretrained wrote>")
    out = Path(r["out_dir"])
    if (out / "model_index.json").exists():  # before any work over a tuned pipeline
        raise FileExistsError(f"{out} already holds a pipeline: give another run.out_dir (run.pipeline={out} tunes it further)")
    torch.manual_seed(r["seed"])
    device = resolve_device(r["device"])
    # float32 weights: bf16 ones barely move at fine-tuning learning rates
    model = DiffusersVideoModel.from_pretrained(r["pipeline"], device=device, dtype=torch.float32, pipeline_size=m["pipeline_size"],
                                                pipeline_frames=m["pipeline_frames"])
    if d["dir"] or any((out / "demos").glob("*.npz")):  # given, or recorded by an earlier call that stopped
        demos = load_expert_episodes(d["dir"] or out / "demos", task=d["task"])
    else:
        demos = record_expert_episodes(d["task"], d["n_episodes"], image_size=d["image_size"], camera=d["camera"], seed=r["seed"],
                                       out_dir=out / "demos")
    log.info("%d demos of %s; fine-tuning %s at %s, %d frames per clip", len(demos), d["task"], type(model.pipeline).__name__,
             model.pipeline_size, model.pipeline_frames)
    stats = finetune_diffusers_video_model(model, demos.episodes, steps=t["steps"], batch_size=t["batch_size"], lr=t["lr"], shift=t["shift"],
                                           time_budget_s=None if t["minutes"] is None else 60 * t["minutes"],
                                           first_frame_prob=t["first_frame_prob"], seed=r["seed"])
    model.pipeline.save_pretrained(out)
    (out / "finetune.json").write_text(json.dumps({**stats, "config": cfg}, indent=2, default=str))
    log.info("done: %s; plan with video=diffusers:%s", stats, out.resolve())
    return stats


if __name__ == "__main__":
    main(sys.argv[1:])
