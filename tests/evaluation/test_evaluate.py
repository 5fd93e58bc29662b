import functools
import json

import pytest

from torchrl_vg.data import ScriptedExpertPolicy
from torchrl_vg.envs import make_metaworld_env
from torchrl_vg.evaluation import evaluate, mean_std, plot_success_curves
from torchrl_vg.video import OracleVideoModel

pytestmark = pytest.mark.metaworld


def test_expert_succeeds_and_stops_at_first_success(tmp_path):
    """With the scripted expert acting (it ignores the goals), every episode succeeds early."""
    make = functools.partial(make_metaworld_env, "handle-press", image_size=32, state="full", sim_state=True, max_episode_steps=120)
    result = evaluate(
        ScriptedExpertPolicy("handle-press"), make, OracleVideoModel(image_size=32, num_frames=3),
        task_text="press the handle down", n_episodes=3, seed=0, n_videos=1, out_dir=tmp_path, progress=False,
    )
    assert result["success_rate"] == 1.0 and all(s < 120 for s in result["episode_steps"])
    assert json.loads((tmp_path / "eval.json").read_text())["successes"] == [True, True, True]
    assert len(list(tmp_path.glob("episode_00_success.mp4"))) == 1
    again = evaluate(
        ScriptedExpertPolicy("handle-press"), make, OracleVideoModel(image_size=32, num_frames=3),
        task_text="press the handle down", n_episodes=3, seed=0, progress=False,
    )
    assert again["episode_steps"] == result["episode_steps"]  # fixed seeds: the same layouts


def test_summaries_and_plot(tmp_path):
    assert mean_std([0.5]) == (0.5, 0.0)
    assert mean_std([0.6, 0.8]) == (0.7, 0.1)
    path = plot_success_curves([{"iteration": 0, "frames": 0, "success_rate": 0.0}, {"iteration": 10, "frames": 1200, "success_rate": 0.4}], tmp_path / "curve.png")
    assert path.stat().st_size > 1000


def test_uneven_seed_counts_leave_the_overall_column_out_and_bad_counts_are_named():
    from torchrl_vg.evaluation import comparison_rows

    _, rows = comparison_rows({"ours": {"door-open": [0.2, 0.4], "handle-press": [1.0]}})
    assert rows == [["Ours", "30.0 ± 10.0", "100.0", "-"]]  # not an overall of the first seed alone
    with pytest.raises(ValueError, match="n_episodes=0 must be an int >= 1"):
        evaluate(None, None, None, task_text="x", n_episodes=0)
