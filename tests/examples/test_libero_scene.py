import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from tests._scripts import load_script
from torchrl_vg.envs.libero import SCENES

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.slow, pytest.mark.skipif(importlib.util.find_spec("libero") is None, reason="LIBERO is not installed")]


def run_example(*words, timeout=600):
    cmd = [sys.executable, str(ROOT / "examples" / "libero_scene.py"), *words]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env={"OMP_NUM_THREADS": "1", **os.environ})


def write_demo_file(folder: Path, task: str, n_frames: int = 6) -> None:
    """A LIBERO-format demonstration file (recorded frames only, upside down as LIBERO stores them)."""
    rng = np.random.default_rng(0)
    with h5py.File(folder / f"{task}_demo.hdf5", "w") as h:
        g = h.create_group("data/demo_0")
        g.create_dataset("obs/agentview_rgb", data=rng.integers(0, 256, (n_frames, 32, 32, 3), dtype=np.uint8))
        g.create_dataset("actions", data=np.zeros((n_frames, 7)))


def test_smoke_preset_runs_algorithm1_on_a_real_libero_task_with_the_oracle(tmp_path):
    """Every phase once on a real LIBERO env (the scene's first task): the oracle's plans (the scripted expert in a copy of
    the task, from the envs' exact state), random and video-guided episodes with the grasp primitive, updates,
    evaluation, the scene table."""
    out = tmp_path / "run"
    load_script("examples/libero_scene.py").main(["preset=smoke", "video=oracle", f"out_dir={out}", f"video.cache_dir={tmp_path / 'cache'}"])
    summary = json.loads((out / "results.json").read_text())  # (in-process: an interpreter costs ~10 s)
    assert [h["iteration"] for h in summary["history"]] == [0, 2]
    (text, stats), = summary["exploration"].items()
    assert stats["video_episodes"] >= 1 and stats["random_episodes"] >= 2
    assert "grasps" in summary and (out / "scene_table.md").read_text().startswith("| LIVING_ROOM_SCENE5 | success (%) |")
    assert not list((tmp_path / "cache").rglob("*.npz"))  # the oracle needs no demos


def test_libero_demo_files_are_converted_once_for_retrieval(tmp_path):
    """demos.hdf5_dir: LIBERO's files converted once to the cache, the nearest-demo model built from them (no env)."""
    from torchrl_vg.experiment import load_run_config, make_video_model
    from torchrl_vg.video import NearestDemoVideoModel

    task = SCENES["LIVING_ROOM_SCENE5"][0]
    demos = tmp_path / "demos"
    demos.mkdir()
    write_demo_file(demos, task)
    example = load_script("examples/libero_scene.py")
    cfg = load_run_config(example.CONFIG, ["preset=smoke", f"demos.hdf5_dir={demos}", f"video.cache_dir={tmp_path / 'cache'}"],
                          shorthands=example.WORDS, resolve=example.resolve_scene)
    model = make_video_model(cfg)
    assert isinstance(model, NearestDemoVideoModel)
    converted = list((tmp_path / "cache").rglob("*.npz"))
    assert [p.name for p in converted] == [f"{task}_0000.npz"] and converted[0].parent.name == "LIVING_ROOM_SCENE5_demos_32px"
    (demos / f"{task}_demo.hdf5").unlink()  # read back from the cache, not converted again
    assert isinstance(make_video_model(cfg), NearestDemoVideoModel)


def test_demo_sources_are_checked_with_the_fix(tmp_path):
    example = load_script("examples/libero_scene.py")  # in-process: an interpreter costs ~10 s
    with pytest.raises(ValueError, match="demos.source=hdf5 reads LIBERO's demonstration files; set demos.hdf5_dir="):
        example.main(["preset=smoke", "demos.source=hdf5", f"out_dir={tmp_path / 'b'}", f"video.cache_dir={tmp_path / 'cache'}"])
    with pytest.raises(ValueError, match=r"demos.source='libero' is unknown for LIBERO; use one of \['auto', 'hdf5', 'expert'\]"):
        example.main(["preset=smoke", "demos.source=libero", f"out_dir={tmp_path / 'c'}", f"video.cache_dir={tmp_path / 'cache'}"])
    with pytest.raises(ValueError, match=r"demos.source=expert records the scripted expert's demos but demos.hdf5_dir=lb90 is set"):
        example.main(["preset=smoke", "demos.source=expert", "demos.hdf5_dir=lb90", f"out_dir={tmp_path / 'd'}"])
    # without LIBERO's files the scripted expert's demos are used, in a folder of their own (never mixed with converted ones)
    from torchrl_vg.experiment import load_run_config, nearest_demo_dir, trained_video_dir

    load = lambda *words: load_run_config(example.CONFIG, ["preset=smoke", *words], shorthands=example.WORDS, resolve=example.resolve_scene)
    assert nearest_demo_dir(load()).name == "LIVING_ROOM_SCENE5_expert_demos_32px"
    assert nearest_demo_dir(load("demos.hdf5_dir=lb90")).name == "LIVING_ROOM_SCENE5_demos_32px"
    assert trained_video_dir(load("video=trained")).name.startswith("LIVING_ROOM_SCENE5_expert_")
