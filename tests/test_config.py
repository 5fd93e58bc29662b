from pathlib import Path

import pytest

from torchrl_vg.config import apply_overrides, load_config, load_experiment_config

BASE = {"env": {"task": "door-open-v3", "image_size": 128, "tasks": ["door-open-v3"]}, "run": {"seed": 0}}


def test_overrides_parse_yaml_values():
    out = apply_overrides(BASE, ["env.image_size=64", "run.seed=3", "env.task=handle-press-v3"])
    assert out == {"env": {"task": "handle-press-v3", "image_size": 64, "tasks": ["door-open-v3"]}, "run": {"seed": 3}}
    assert BASE["env"]["image_size"] == 128  # the original is not changed


@pytest.mark.parametrize(
    "word, match",
    [
        ("env.image_size", "must look like section.key=value"),
        ("image_size=64", "one section and one key"),
        ("model.size=3", "unknown section 'model'"),
        ("env.size=3", "unknown key 'size' in 'env'"),
        ("env.imagesize=3", r"unknown key 'imagesize' in 'env' \(did you mean 'image_size'\?\); keys: \['image_size', 'task', 'tasks'\]"),
        ("evn.task=x", r"unknown section 'evn' \(did you mean 'env'\?\)"),
        ("env.task=", "has no value: write env.task=<value>"),
        ("env.tasks=door-open-v3", r"env.tasks takes a list; write env.tasks=\[door-open-v3\]"),
    ],
)
def test_bad_overrides_are_named(word, match):
    with pytest.raises(ValueError, match=match):
        apply_overrides(BASE, [word])


def _experiment_yaml(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text(
        "run:\n  preset: auto\n  ablation: none\n  out_dir: runs/x\nenv:\n  image_size: 128\n  task: door-open-v3\n"
        "explore:\n  video_every: 200\n"
        "presets:\n  paper: {}\n  small: {env.image_size: 64}\n"
        "ablations:\n  none: {}\n  no_video: {explore.video_every: 0}\n"
    )
    return path


def test_experiment_config_order_preset_ablation_words(tmp_path):
    from torchrl_vg.config import load_experiment_config

    short = {"preset": "run.preset", "ablation": "run.ablation", "task": "env.task"}
    path = _experiment_yaml(tmp_path)
    cfg = load_experiment_config(path, ["preset=small", "ablation=no_video", "task=handle-press-v3"], shorthands=short)
    assert cfg["env"] == {"image_size": 64, "task": "handle-press-v3"} and cfg["explore"]["video_every"] == 0
    # the command line wins over the preset; auto asks choose_preset
    cfg = load_experiment_config(path, ["env.image_size=96"], shorthands=short, choose_preset=lambda: "small")
    assert cfg["env"]["image_size"] == 96 and cfg["run"]["preset"] == "small"
    with pytest.raises(ValueError, match="preset='big' is unknown"):
        load_experiment_config(path, ["preset=big"], shorthands=short)
    with pytest.raises(ValueError, match="unknown word 'presett'"):
        load_experiment_config(path, ["presett=small"], shorthands=short)


def test_a_saved_run_config_is_the_base_of_a_resumed_one(tmp_path):
    from torchrl_vg.config import load_experiment_config

    short = {"preset": "run.preset", "ablation": "run.ablation", "task": "env.task"}
    path = _experiment_yaml(tmp_path)
    first = load_experiment_config(path, ["preset=small", "task=handle-press-v3", "ablation=no_video"], shorthands=short)
    del first["explore"]  # a section the YAML has gained since the run was made keeps its base values (what the code did before it)
    again = load_experiment_config(path, ["env.image_size=32"], shorthands=short, saved=first)
    assert again["env"] == {"image_size": 32, "task": "handle-press-v3"} and again["run"]["preset"] == "small"
    assert again["explore"] == {"video_every": 200}  # not the preset's or ablation's newer value: the run goes on as it ran
    with pytest.raises(ValueError, match=r"preset='paper' differs from the run's own preset \('small'"):
        load_experiment_config(path, ["preset=paper"], shorthands=short, saved=first)
    # the keys the saved weights were built for stay; the others may change
    with pytest.raises(ValueError, match=r"env.image_size=32 differs from the run's own 64"):
        load_experiment_config(path, ["env.image_size=32"], shorthands=short, saved=first, fixed=("env.image_size",))
    assert load_experiment_config(path, ["env.task=door-open-v3"], shorthands=short, saved=first, fixed=("env.image_size",))["env"]["task"] == "door-open-v3"


@pytest.mark.parametrize("word", ["-h", "--help"])
def test_help_prints_the_config_file_and_exits_zero(word, capsys):
    root = Path(__file__).resolve().parent.parent
    with pytest.raises(SystemExit) as stop:
        load_experiment_config(root / "configs" / "metaworld_door_open.yaml", ["preset=small", word], shorthands={"preset": "run.preset"})
    assert stop.value.code == 0
    printed = capsys.readouterr().out
    assert "words: preset=paper|small|smoke" in printed and "steps_per_subgoal: 40" in printed
    with pytest.raises(SystemExit):
        load_config(root / "configs" / "train_video_model.yaml", [word])
    assert "run:" in capsys.readouterr().out
