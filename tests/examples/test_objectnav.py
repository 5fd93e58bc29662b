import json

import pytest

from tests._scripts import load_script

pytest.importorskip("miniworld")


def test_smoke_preset_runs_algorithm1_on_the_three_targets(tmp_path):
    out = tmp_path / "run"
    results = load_script("examples/objectnav.py").main(["preset=smoke", f"out_dir={out}", "train.ckpt_every=2"])
    targets = ["go to the medkit", "go to the office chair", "go to the red box"]
    assert sorted(results["exploration"]) == targets  # one multi-task run over the studio's three targets
    for row in results["exploration"].values():
        assert row["random_episodes"] == 2 + 1 and row["video_episodes"] == 2  # + 1 random at iteration 2; video at 1 and 2
    final = results["final"]
    assert final["iteration"] == 2 and all(0.0 <= final[t] <= 1.0 for t in targets) and 0.0 <= final["success_rate"] <= 1.0
    saved = json.loads((out / "results.json").read_text())
    assert saved["buffer"]["pools"]["video"]["episodes"] == 6 and (out / "history.json").exists()
    assert all((out / "eval" / "iter_000002" / f"task_{i:02d}" / "eval.json").exists() for i in range(3))
    logged = (out / "logs" / "train" / "scalars" / "loss.csv").read_text().splitlines()  # TorchRL's CSV logger, every update
    assert len(logged) >= 4
    # the folder holds a run now: a new one there is refused, resume=true goes on from its checkpoint (config.json, then words)
    with pytest.raises(FileExistsError, match="resume=true"):
        load_script("examples/objectnav.py").main(["preset=smoke", f"out_dir={out}"])
    more = load_script("examples/objectnav.py").main([f"out_dir={out}", "resume=true", "train.iterations=4"])
    assert more["final"]["iteration"] == 4 and more["exploration"]["go to the red box"]["video_episodes"] == 4
    scored = load_script("examples/objectnav.py").main([f"out_dir={out}", "eval_only=true"])
    assert 0.0 <= scored["final"]["success_rate"] <= 1.0 and (out / "eval_only" / "iter_000004").is_dir()
