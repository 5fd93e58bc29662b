import csv
import json
import logging
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_vg.experiment import load_run_config, save_config

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.metaworld


def run_example(*words, timeout=300):
    cmd = [sys.executable, str(ROOT / "examples" / "metaworld_door_open.py"), *words]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env={"OMP_NUM_THREADS": "1", **__import__("os").environ})


def test_smoke_preset_runs_end_to_end_and_resumes(tmp_path, caplog):
    out = tmp_path / "run"
    result = run_example("preset=smoke", f"out_dir={out}")
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((out / "results.json").read_text())
    assert [h["iteration"] for h in summary["history"]] == [0, 4, 8]
    assert summary["exploration"]["open the door"]["video_episodes"] == 2  # iterations 3 and 6
    assert summary["exploration"]["open the door"]["random_episodes"] == 2 + 2  # + 1 at 4 and 8
    assert (out / "success_curve.png").stat().st_size > 1000
    assert list((out / "eval" / "iter_000008" / "task_00").glob("episode_00_*.mp4"))
    assert (out / "checkpoints" / "trainer.pt").exists() and (out / "checkpoints" / "replay" / "replay_buffer.pt").exists()
    with open(next((out / "logs").rglob("loss.csv"))) as f:
        assert len(list(csv.reader(f))) >= 6  # a loss every 2 updates
    assert "results:" in result.stderr and "final success rate" in result.stderr

    # resume=true continues from the last checkpoint (step 12) to the new end (in-process: an interpreter costs ~10 s)
    caplog.set_level(logging.INFO)
    load_example().main(["preset=smoke", f"out_dir={out}", "resume=true", "train.iterations=10", "train.eval_every=5"])
    assert "resumed from" in caplog.text and "at step 12" in caplog.text
    history = json.loads((out / "results.json").read_text())["history"]
    assert [h["iteration"] for h in history] == [0, 4, 8, 10]

    # eval_only=true scores the last checkpoint with another protocol and trains nothing
    load_example().main(["preset=smoke", f"out_dir={out}", "eval_only=true", "eval.steps_per_subgoal=4", "eval.max_episode_steps=20"])  # in-process
    only_file = next((out / "eval_only").rglob("eval_only.json"))
    only = json.loads(only_file.read_text())
    episodes = json.loads((only_file.parent / "task_00" / "eval.json").read_text())
    assert only["iteration"] == 10 and "open the door" in only["result"]
    assert episodes["n_episodes"] == 2 and max(episodes["episode_steps"]) <= 20
    assert json.loads((out / "results.json").read_text())["history"] == history  # untouched
    assert json.loads((out / "config.json").read_text())["eval"]["max_episode_steps"] == 30


def test_trained_video_model_is_trained_once_and_cached(tmp_path, caplog):
    words = ["preset=smoke", "video=trained", f"video.cache_dir={tmp_path / 'cache'}", "train.iterations=2", "eval.n_episodes=1"]
    first = run_example(*words, f"out_dir={tmp_path / 'a'}")
    assert first.returncode == 0, first.stderr[-3000:]
    assert "training the small video model" in first.stderr
    cached = list((tmp_path / "cache").rglob("video_model.pt"))
    assert len(cached) == 1 and list((tmp_path / "cache").rglob("generated_vs_real.png"))
    # the cached model, now editing the plans retrieved from its own training demos (the default demos beside it;
    # in-process: the command line ran above, and an interpreter costs ~10 s)
    caplog.set_level(logging.INFO)
    load_example().main([*words, f"out_dir={tmp_path / 'b'}", "video.edit=0.5"])
    assert "video model: reusing" in caplog.text and "recording" not in caplog.text
    assert "editing the nearest demo's plan (strength 0.5" in caplog.text and "RetrievalEditVideoModel" in caplog.text
    # another learning rate: refused, naming the words that reuse the cached model (in-process: an interpreter costs ~10 s)
    with pytest.raises(ValueError, match=r"trained with other lr=0.0001.*pass video.lr=0.0001 to use it"):
        load_example().main([*words, f"out_dir={tmp_path / 'c'}", "video.lr=0.002"])


def load_example():
    """The example as a module: in-process calls of the main() the command line calls (an interpreter costs ~10 s)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("metaworld_door_open", ROOT / "examples" / "metaworld_door_open.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    return example


def test_example_rejects_bad_words(tmp_path):
    example = load_example()
    with pytest.raises(Exception, match="unknown key 'imagesize'"):
        example.main(["env.imagesize=32", f"out_dir={tmp_path}"])
    with pytest.raises(Exception, match="preset='huge' is unknown"):
        example.main(["preset=huge", f"out_dir={tmp_path}"])
    with pytest.raises(Exception, match="'door-opening' is not a Meta-World v3 task"):
        example.main(["preset=smoke", "task=door-opening", f"out_dir={tmp_path}"])
    with pytest.raises(ValueError, match="video.edit=0.5 edits retrieved plans with a diffusion video model, but video.model='oracle'"):
        example.main(["preset=smoke", "video.edit=0.5", f"out_dir={tmp_path}"])
    with pytest.raises(ValueError, match=r"video=avdc:model-24.pt reads CLIP ViT-B/32 text embeddings: set video.text_encoder="):
        example.main(["preset=smoke", "video=avdc:model-24.pt", f"out_dir={tmp_path}"])
    with pytest.raises(ValueError, match=r"video='orcale' is neither a choice nor a file: use trained \| oracle"):
        example.main(["preset=smoke", "video=orcale", f"out_dir={tmp_path}"])
    with pytest.raises(ValueError, match="log.wandb_mode='Online' must be offline or online"):
        example.main(["preset=smoke", "log.wandb_mode=Online", f"out_dir={tmp_path}"])
    with pytest.raises(ValueError, match=r"policy.preset='smal' is unknown"):
        example.main(["preset=smoke", "policy.preset=smal", f"out_dir={tmp_path}"])
    # before any long phase: resume needs a checkpoint, a new run an unused folder
    with pytest.raises(FileNotFoundError, match=r"resume=true: out_dir=.* has no checkpoint"):
        example.main(["preset=smoke", "resume=true", f"out_dir={tmp_path}"])
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "trainer.pt").write_bytes(b"")
    with pytest.raises(FileExistsError, match="already holds a run: add resume=true"):
        example.main(["preset=smoke", f"out_dir={tmp_path}"])
    # a resumed run keeps what its weights were built for; door-open and door-open-v3 are the same task
    save_config(load_run_config(example.CONFIG, ["preset=smoke"]), tmp_path / "config.json")
    with pytest.raises(ValueError, match="task=handle-press-v3 differs from the run's own door-open-v3"):
        example.main(["task=handle-press", "resume=true", f"out_dir={tmp_path}"])
    with pytest.raises(ValueError, match=r"env.image_size=64 differs from the run's own 32"):
        example.main(["env.image_size=64", "task=door-open", "resume=true", f"out_dir={tmp_path}"])


def test_nearest_demo_video_model_records_its_demos_once(tmp_path, caplog):
    words = ["preset=smoke", "video=nearest", f"video.cache_dir={tmp_path / 'cache'}", "train.iterations=2", "eval.n_episodes=1"]
    caplog.set_level(logging.INFO)
    load_example().main([*words, f"out_dir={tmp_path / 'a'}"])  # in-process (the command line: the tests above)
    assert "recording" in caplog.text and json.loads((tmp_path / "a" / "results.json").read_text())["history"]
    demos = list((tmp_path / "cache").rglob("*.npz"))
    assert demos
    caplog.clear()
    load_example().main([*words[:-2], "eval_only=true", f"out_dir={tmp_path / 'a'}", f"video=nearest:{demos[0].parent}"])
    assert "recording" not in caplog.text and list((tmp_path / "a" / "eval_only").glob("*_1ep_seed1000_nearest-*"))
    # demos of another size than the env's: one clear error before training, not at the first plan
    with pytest.raises(ValueError, match=r"the video model plans \(32, 32\) frames but env.image_size=64"):
        load_example().main(["preset=smoke", "env.image_size=64", f"video=nearest:{demos[0].parent}", f"out_dir={tmp_path / 'c'}"])
