import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.metaworld


def test_example_runs_with_tiny_overrides(tmp_path):
    out = tmp_path / "run"
    cmd = [
        sys.executable, str(ROOT / "examples" / "metaworld_door_open.py"),
        f"run.out_dir={out}", "env.image_size=32", "env.max_episode_steps=20", "demos.n_episodes=1",
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    for name in ("random_rollout.mp4", "expert_demo.mp4", "expert_demo_frames.png"):
        assert (out / name).stat().st_size > 0
    assert len(list((out / "demos").glob("*.npz"))) == 1


def test_example_rejects_unknown_override(tmp_path):
    cmd = [sys.executable, str(ROOT / "examples" / "metaworld_door_open.py"), "env.imagesize=32"]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert result.returncode != 0 and "unknown key 'imagesize'" in result.stderr
