import json

import pytest

from tests._scripts import load_script
from tests.examples.test_metaworld_door_open import run_example


@pytest.mark.metaworld
def test_grounding_gap_scores_one_checkpoint_with_each_planner(tmp_path, capsys):
    out = tmp_path / "run"
    # the paper's w/o rand (no random episode at all), with the goal pathway options
    words = ["preset=smoke", "ablation=no_bootstrap", "policy.goal_size=16", "policy.goal_augment=shift+blur+noise", "train.iterations=4"]
    trained = run_example(*words, f"out_dir={out}")
    assert trained.returncode == 0, trained.stderr[-3000:]
    assert "goal size 16, goal augmentation GoalAugmentation(kinds=shift+blur+noise, p=0.5" in trained.stderr
    exploration = json.loads((out / "results.json").read_text())["exploration"]["open the door"]
    assert exploration["random_episodes"] == 0 and exploration["video_episodes"] >= 1

    bench = load_script("bench/grounding_gap.py")
    result = bench.main([str(out), "--video", "nearest", f"video.cache_dir={tmp_path / 'cache'}", "eval.n_episodes=2"])
    assert [r["video"] for r in result["rows"]] == ["oracle", "nearest"]  # oracle first, though not named
    oracle, nearest = (r["success_rate"] for r in result["rows"])
    assert result["rows"][1]["gap"] == pytest.approx(oracle - nearest) and result["rows"][0]["gap"] == 0
    assert all(r["n_episodes"] == 2 and r["eval_seed"] == 1000 for r in result["rows"])
    assert result["exploration"]["open the door"]["video_episodes"] == exploration["video_episodes"]
    assert json.loads((out / "grounding_gap.json").read_text()) == json.loads(json.dumps(result))
    printed = capsys.readouterr().out
    assert "gap (points)" in printed and "video-guided episodes" in printed
    assert len(list((out / "eval_only").glob("*_oracle_trailing"))) == 1 and len(list((out / "eval_only").glob("*_nearest_trailing"))) == 1
    # no words: the run's own last evaluation (same checkpoint, same layouts) is a row, not evaluated again
    again = bench.grounding_gap(out, ["oracle"], [])
    final = json.loads((out / "results.json").read_text())["final"]
    assert [r["video"] for r in again["rows"]] == ["oracle", "oracle (the run's own final evaluation)"]
    assert again["rows"][1]["success_rate"] == final["success_rate"] and again["rows"][1]["iteration"] == final["iteration"]


def test_grounding_gap_needs_a_run_folder(tmp_path):
    with pytest.raises(SystemExit):
        load_script("bench/grounding_gap.py").main([str(tmp_path), "--video", "oracle"])
