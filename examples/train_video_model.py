"""Train the text-conditioned video model on action-free expert demos (frames only).

    python examples/train_video_model.py [section.key=value ...]   # e.g. train.minutes=10
    python examples/train_video_model.py train.resume=true train.minutes=30   # 30 more minutes of the same run

Records (or loads) demos, trains with an EMA, and writes checkpoints and grids of real vs
generated frames (samples/step_*.png, generated_vs_real.png) under run.out_dir.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import torchrl_vg

torchrl_vg.setup_headless()  # MUJOCO_GL (egl unless set) before anything imports mujoco; triton before GL
from torchrl_vg.config import load_config
from torchrl_vg.data import load_expert_episodes, record_expert_episodes
from torchrl_vg.video import AVDCVideoModel
from torchrl_vg.video.avdc_video_model import preset_config
from torchrl_vg.video.text import make_text_encoder
from torchrl_vg.acceleration import resolve_compile, resolve_device
from torchrl_vg.video.training import train_video_model

log = logging.getLogger("train_video_model")
CONFIG = Path(__file__).resolve().parent.parent / "configs" / "train_video_model.yaml"


def main(argv: list[str]) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    cfg = load_config(CONFIG, argv)
    out = Path(cfg["run"]["out_dir"])
    d = cfg["demos"]
    if not cfg["train"]["resume"] and (out / "video_model.pt").exists():  # before recording demos over the old ones
        raise FileExistsError(f"{out / 'video_model.pt'} already exists: add train.resume=true to train it on, or give another run.out_dir")
    if d["dir"] or (cfg["train"]["resume"] and any((out / "demos").glob("*.npz"))):  # a resumed run keeps its demos
        demos = load_expert_episodes(d["dir"] or out / "demos", task=d["task"])
    else:
        demos = record_expert_episodes(d["task"], d["n_episodes"], image_size=d["image_size"], camera=d["camera"], seed=cfg["run"]["seed"], out_dir=out / "demos")
    log.info("%d demos of %s (%d frames each on average)", len(demos), d["task"], sum(len(e) for e in demos) // max(len(demos), 1))
    m = cfg["model"]
    device = resolve_device(cfg["run"]["device"])
    text = make_text_encoder(m["text_encoder"])
    # the preset's UNet with the text encoder's width: MiniLM's 384 (the default) or CLIP's
    model = AVDCVideoModel(preset_config(m["preset"], text), image_size=d["image_size"], num_frames=m["num_frames"], num_inference_steps=m["num_inference_steps"],
                           residual=m["residual"], prediction_type=m["prediction_type"], reference_plan=m["reference_plan"],
                           precision=m["precision"], text_encoder=text)
    log.info("model %s: %.1fM parameters; training for at most %s min", m["preset"], sum(p.numel() for p in model.parameters()) / 1e6, cfg["train"]["minutes"])
    t = cfg["train"]
    stats = train_video_model(
        model,
        demos.episodes,
        steps=t["steps"],
        out_dir=out,
        batch_size=t["batch_size"],
        lr=t["lr"],
        time_budget_s=None if t["minutes"] is None else 60 * t["minutes"],
        sample_every=t["sample_every"],
        ckpt_every=t["ckpt_every"],
        seed=cfg["run"]["seed"],
        first_frame_prob=t["first_frame_prob"],
        resume=t["resume"],
        compile=resolve_compile(t["compile"], device),
        device=device,
    )
    log.info("done: %s; checkpoint %s, grid %s", stats, (out / "video_model.pt").resolve(), (out / "generated_vs_real.png").resolve())


if __name__ == "__main__":
    main(sys.argv[1:])
