"""examples/compare.py on the kitchen (env=kitchen): its expert's demos with actions feed a baseline, ours runs through
the kitchen example's config, both scored on the same layouts with the kitchen's oracle. (Meta-World's smoke run:
tests/baselines/test_behaviour_cloning.py.)"""

import json

import pytest

from tests._scripts import load_script

pytestmark = pytest.mark.metaworld  # real MuJoCo envs


def test_compare_runs_a_baseline_and_ours_on_a_kitchen_subtask(tmp_path):
    compare = load_script("examples/compare.py")
    words = ["preset=smoke", "env=kitchen", 'tasks=["slide cabinet"]', "methods=[bc,ours]", f"out_dir={tmp_path}", "env.image_size=16",
             "env.max_episode_steps=8", "demos.n_episodes=1", "policy.horizon=4", "policy.n_action_steps=2", "eval.n_episodes=1",
             "eval.steps_per_subgoal=3", "eval.max_episode_steps=8", "ours.words=[train.ckpt_every=2]"]
    results = compare.main(words)
    assert set(results) == {"bc", "ours"} and all(len(r["slide cabinet"]) == 1 for r in results.values())
    assert (tmp_path / "comparison.md").read_text().splitlines()[0] == "| method | slide cabinet | overall |"
    ours = json.loads((tmp_path / "slide cabinet" / "ours" / "seed_0" / "config.json").read_text())
    assert ours["env"]["tasks"] == ["slide cabinet"] and ours["env"]["camera"] is None and ours["policy"]["horizon"] == 4
    demos = sorted((tmp_path / "demos" / "slide cabinet").glob("*.npz"))
    assert len(demos) == 1  # the kitchen expert's, with its actions (bc trained on them)
    settings = json.loads((tmp_path / "slide cabinet" / "bc" / "seed_0" / "settings.json").read_text())
    assert settings["run"]["env"] == "kitchen" and settings["env"]["camera"] is None
    with pytest.raises(ValueError, match=r"AVDC's action baseline needs Meta-World's depth and object masks, not env=kitchen"):
        compare.main([*words[:3], "methods=[avdc]", f"out_dir={tmp_path / 'avdc'}"])
    with pytest.raises(ValueError, match=r"task='open the door' is not one of the paper's LIBERO tasks; use a name or text of"):
        compare.main(["preset=smoke", "env=libero", 'tasks=["open the door"]', "methods=[bc]", f"out_dir={tmp_path / 'libero'}"])
    with pytest.raises(ValueError, match=r"task='slide cabinets' is not a kitchen subtask"):
        compare.main(["preset=smoke", "env=kitchen", 'tasks=["slide cabinets"]', "methods=[bc]", f"out_dir={tmp_path / 'bad'}"])


def test_compare_names_the_rows_of_a_subgoal_image_model_s_goals_susie(tmp_path):
    """video=<a SuSIE-style checkpoint>: it is loaded as a SubgoalImageModel, the goal-conditioned baseline's row is SuSIE*."""
    from torchrl_vg.data import record_expert_episodes
    from torchrl_vg.video import SubgoalImageModel
    from torchrl_vg.video.subgoal_image_model import train_subgoal_image_model

    demos = record_expert_episodes("handle-press-v3", 1, image_size=32, seed=0, progress=False)  # real frames
    susie = SubgoalImageModel("tiny", image_size=32, num_frames=3, subgoal_steps=(2, 3), num_inference_steps=2)
    train_subgoal_image_model(susie, demos.episodes, steps=2, out_dir=tmp_path / "susie", batch_size=2, progress=False)
    compare = load_script("examples/compare.py")
    words = ["preset=smoke", "tasks=[handle-press-v3]", f"video={tmp_path / 'susie' / 'subgoal_image_model.pt'}", "demos.n_episodes=1",
             "eval.n_episodes=1", "eval.max_episode_steps=12"]
    results = compare.main([*words, "methods=[gcbc,ours]", f"out_dir={tmp_path / 'cmp'}"])
    assert len(results["gcbc"]["handle-press-v3"]) == 1 and len(results["ours"]["handle-press-v3"]) == 1
    table = (tmp_path / "cmp" / "comparison.md").read_text().splitlines()
    assert table[2].startswith("| SuSIE* (GCBC) |") and table[3].startswith("| Ours w/ SuSIE |")
    ours = json.loads((tmp_path / "cmp" / "handle-press-v3" / "ours" / "seed_0" / "config.json").read_text())
    assert ours["video"]["model"].endswith("subgoal_image_model.pt") and ours["video"]["model_size"] is None
    with pytest.raises(ValueError, match=r"AVDC tracks flow through a video model's frames, not a SuSIE-style model's subgoals"):
        compare.main([*words, "methods=[avdc]", f"out_dir={tmp_path / 'avdc'}"])


def test_reused_runs_of_ours_are_one_per_seed():
    """ours.results: one finished run per seed; a run named for two seeds would be counted twice in the mean, so it is refused."""
    compare = load_script("examples/compare.py")
    assert compare.reused_ours({"door-open": ["a/results.json", "b/results.json"]}, [4, 5], lambda t: t + "-v3") == {
        ("door-open-v3", 4): "a/results.json", ("door-open-v3", 5): "b/results.json"}
    assert compare.reused_ours({"door-open-v3": None}, [0]) == {}  # null: trained here
    with pytest.raises(ValueError, match=r"ours.results\['door-open-v3'\] gives 1 run\(s\) for the 2 seeds \[0, 1\]"):
        compare.main(["preset=smoke", "tasks=[door-open-v3]", "seeds=[0,1]", "methods=[ours]", "ours.results={door-open-v3: a.json}"])
    with pytest.raises(FileNotFoundError, match=r"ours.results names runs with no results.json: \['no/such/results.json'\]"):
        compare.main(["preset=smoke", "tasks=[door-open-v3]", "methods=[ours]", "ours.results={door-open-v3: no/such/results.json}"])
    with pytest.raises(ValueError, match=r"must map a task to its runs' results.json"):
        compare.reused_ours(["a.json"], [0])


def test_compare_runs_the_single_action_baselines_and_ours_on_object_navigation(tmp_path):
    """env=objectnav: its discrete actions take bc and gcbc (the diffusion baselines are refused), ours is the scene's one
    multi-task run (examples/objectnav.py's), trained for the first target and reused for the second, read per target."""
    pytest.importorskip("miniworld")
    compare = load_script("examples/compare.py")
    words = ["preset=smoke", "env=objectnav", 'tasks=["studio/red box","go to the medkit"]', f"out_dir={tmp_path}", "demos.n_episodes=1",
             "env.max_episode_steps=10", "eval.n_episodes=1", "eval.max_episode_steps=10", "train.steps=2"]
    results = compare.main([*words, "methods=[bc,gcbc,mt_bc,ours]"])
    assert set(results) == {"bc", "gcbc", "mt_bc", "ours"} and all(set(r) == {"studio/red box", "studio/medkit"} for r in results.values())
    multi = json.loads((tmp_path / "multi_task" / "mt_bc" / "seed_0" / "eval" / "eval.json").read_text())  # one run, both targets
    assert results["mt_bc"]["studio/red box"] == [multi["go to the red box"]] and set(json.loads(
        (tmp_path / "multi_task" / "mt_bc" / "seed_0" / "settings.json").read_text())["tasks"]) == {"studio/red box", "studio/medkit"}
    assert sorted(p.name for p in tmp_path.iterdir() if (p / "ours").is_dir()) == ["studio"]  # one run for the scene
    saved = json.loads((tmp_path / "studio" / "ours" / "seed_0" / "results.json").read_text())
    assert results["ours"]["studio/medkit"] == [saved["final"]["go to the medkit"]]  # its target's rate, not the scene's
    ours = json.loads((tmp_path / "studio" / "ours" / "seed_0" / "config.json").read_text())
    assert ours["env"]["scene"] == "studio" and ours["policy"]["preset"] == "nav_small" and ours["eval"]["steps_per_subgoal"] == 3
    settings = json.loads((tmp_path / "studio" / "red box" / "gcbc" / "seed_0" / "settings.json").read_text())
    assert settings["policy"]["horizon"] == 1 and settings["eval"]["max_episode_steps"] == 10  # the family's words, then the command's
    demos = sorted((tmp_path / "demos" / "studio" / "medkit").glob("*.npz"))
    assert len(demos) == 1  # the navigation expert's, with its actions
    with pytest.raises(ValueError, match=r"methods \['dp_gcbc'\] predict continuous action chunks and env=objectnav's actions are discrete"):
        compare.main([*words, "methods=[dp_gcbc]", f"out_dir={tmp_path / 'dp'}"])
    with pytest.raises(ValueError, match=r"task='red box' is not an object-navigation task"):
        compare.main(["preset=smoke", "env=objectnav", "tasks=[red box]", "methods=[bc]", f"out_dir={tmp_path / 'bad'}"])
