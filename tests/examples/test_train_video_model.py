import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.metaworld


def test_train_video_model_example_runs_with_tiny_overrides(tmp_path):
    out = tmp_path / "run"
    cmd = [
        sys.executable, str(ROOT / "examples" / "train_video_model.py"),
        f"run.out_dir={out}", "demos.n_episodes=1", "demos.image_size=16", "train.steps=2",
        "train.batch_size=2", "train.sample_every=1", "train.ckpt_every=2", "model.num_inference_steps=2",
        "train.compile=false",  # a first torch.compile takes minutes on a fresh machine
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert (out / "video_model.pt").stat().st_size > 0 and (out / "generated_vs_real.png").stat().st_size > 0
    assert len(list((out / "samples").glob("step_*.png"))) == 2 and len(list((out / "demos").glob("*.npz"))) == 1
    # running it again without train.resume=true would record demos and a model over these: refused first
    import importlib.util

    spec = importlib.util.spec_from_file_location("train_video_model", ROOT / "examples" / "train_video_model.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    with pytest.raises(FileExistsError, match=r"video_model.pt already exists: add train.resume=true"):
        example.main([f"run.out_dir={out}"])
