"""examples/ablations.py at smoke sizes: two variants' runs, the table and the exploration plot; a second call reuses them."""

import json

import pytest

from tests._scripts import load_script

pytestmark = pytest.mark.metaworld


def test_the_ablation_table_runs_each_variant_once_and_reuses_it(tmp_path, caplog):
    ablations = load_script("examples/ablations.py")
    first = ablations.main(["preset=smoke", f"out_dir={tmp_path}"])
    assert set(first["results"]) == {"full", "wo_video"} and all(len(v["handle-press-v3"]) == 1 for v in first["results"].values())
    assert first["exploration"]["wo_video"]["handle-press-v3"] == [[]]  # no video-guided episode without video
    assert len(first["exploration"]["full"]["handle-press-v3"][0]) >= 1
    table = (tmp_path / "ablations.md").read_text()
    assert "| Ours (full) |" in table and "| w/o video |" in table and "no action labels" in table
    assert "Ours (full) 3 iterations" in table and "w/o video 3 iterations" in table and "no video-guided episode." in table
    assert (tmp_path / "ablations_exploration.png").stat().st_size > 0 and (tmp_path / "ablations.png").stat().st_size > 0
    run = json.loads((tmp_path / "handle-press-v3" / "wo_video" / "seed_0" / "config.json").read_text())
    assert run["explore"]["video_every"] == 0 and run["run"]["preset"] == "smoke"
    with caplog.at_level("INFO"):
        again = ablations.main(["preset=smoke", f"out_dir={tmp_path}"])
    assert again == first and sum("reusing the finished run" in r.getMessage() for r in caplog.records) == 2
    with pytest.raises(ValueError, match=r"variants \['wo_everything'\] are unknown; use any of \['full', "):
        ablations.main(["preset=smoke", "variants=[wo_everything]", f"out_dir={tmp_path}"])
