"""examples/kitchen.py at smoke sizes: every phase once on a real kitchen subtask, plans retrieved from the scripted
expert's demos; the bad words it refuses."""

import json

import pytest

from tests._scripts import load_script

pytestmark = pytest.mark.metaworld  # a real MuJoCo env


def test_smoke_preset_runs_algorithm1_on_a_kitchen_subtask(tmp_path):
    kitchen = load_script("examples/kitchen.py")
    out = tmp_path / "run"
    results = kitchen.main(["preset=smoke", f"out_dir={out}", f"video.cache_dir={tmp_path / 'cache'}"])
    assert set(results["final"]) >= {"success_rate", "slide the cabinet door open"}
    assert results["exploration"]["slide the cabinet door open"]["video_episodes"] >= 1
    demos = sorted((tmp_path / "cache" / "kitchen_demos_16px").glob("*.npz"))
    assert [p.name for p in demos] == ["slide cabinet_0000.npz"]  # the expert's demo, recorded once into the cache
    assert json.loads((out / "config.json").read_text())["env"]["tasks"] == ["slide cabinet"]
    with pytest.raises(ValueError, match="the kitchen has one scene, 'kitchen'"):
        kitchen.main(["preset=smoke", "env.task=kitchen2", f"out_dir={tmp_path / 'refused'}"])


def test_the_oracle_plans_the_expert_from_each_episodes_state(tmp_path):
    kitchen = load_script("examples/kitchen.py")
    results = kitchen.main(["preset=smoke", "video=oracle", "env.tasks=[light switch]", f"out_dir={tmp_path}"])
    assert "turn on the light switch" in results["final"] and results["exploration"]["turn on the light switch"]["video_episodes"] >= 1
