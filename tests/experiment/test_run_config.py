import json
from pathlib import Path

import pytest

from torchrl_vg.experiment import FIXED_ON_RESUME, load_run_config, save_config

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "metaworld_door_open.yaml"


def test_a_resumed_run_starts_from_its_own_config_and_keeps_its_fixed_keys(tmp_path):
    first = load_run_config(CONFIG, ["preset=smoke", "task=handle-press", "train.iterations=3", f"out_dir={tmp_path}"])
    assert first["env"]["task"] == "handle-press-v3" and first["train"]["iterations"] == 3
    save_config({**first, "run": {**first["run"], "resume": True}}, tmp_path / "config.json")
    assert json.loads((tmp_path / "config.json").read_text())["run"]["resume"] is False  # a later call gives it again
    # no preset word: the saved smoke config, not the auto preset; a word on top is applied
    again = load_run_config(CONFIG, ["resume=true", "train.iterations=5", f"out_dir={tmp_path}"])
    assert again["run"]["preset"] == "smoke" and again["env"]["image_size"] == 32 and again["train"]["iterations"] == 5
    assert again["run"]["resume"] is True
    for dotted in FIXED_ON_RESUME:
        section, key = dotted.split(".")
        value = {"kind": "mlp", "preset": "paper", "camera": "top"}.get(key, 16 if key != "horizon" else 8)
        with pytest.raises(ValueError, match=f"{dotted}=.* differs from the run's own"):
            load_run_config(CONFIG, ["resume=true", f"{dotted}={value}", f"out_dir={tmp_path}"])
    with pytest.raises(ValueError, match="task=door-open-v3 differs from the run's own handle-press-v3"):
        load_run_config(CONFIG, ["resume=true", "task=door-open", f"out_dir={tmp_path}"])
    # without resume the folder's config.json is not read
    assert load_run_config(CONFIG, ["preset=small", f"out_dir={tmp_path}"])["env"]["image_size"] == 64


@pytest.mark.parametrize(
    ("word", "message"),
    [
        ("task=door-opening", "'door-opening' is not a Meta-World v3 task"),
        ("video=orcale", r"video='orcale' is neither a choice nor a file: use trained \| oracle"),
        ("policy.preset=smal", "policy.preset='smal' is unknown"),
        ("log.wandb_mode=Online", "log.wandb_mode='Online' must be offline or online"),
        ("env.imagesize=32", "unknown key 'imagesize'"),
    ],
)
def test_bad_words_are_named_before_anything_runs(word, message, tmp_path):
    with pytest.raises(ValueError, match=message):
        load_run_config(CONFIG, ["preset=smoke", word, f"out_dir={tmp_path}"])
    assert not any(tmp_path.iterdir())  # nothing written


def test_video_choices_that_are_no_file(tmp_path):
    checkpoint = tmp_path / "model.pt"
    checkpoint.write_bytes(b"")
    for choice in ("trained", "oracle", "nearest", "nearest:some/demos", "avdc:model-24.pt", str(checkpoint)):
        assert load_run_config(CONFIG, ["preset=smoke", f"video={choice}", f"out_dir={tmp_path}"])["video"]["model"] == choice


def test_object_navigation_checks_its_scene_and_its_mlp_presets(tmp_path):
    from torchrl_vg.envs.objectnav import objectnav_scene

    config = CONFIG.with_name("objectnav.yaml")
    words = {"shorthands": {"scene": "env.scene", "out_dir": "run.out_dir", "resume": "run.resume", "policy": "policy.preset"},
             "resolve": objectnav_scene, "task_key": "scene"}
    cfg = load_run_config(config, [f"out_dir={tmp_path}"], **words)
    assert cfg["env"]["scene"] == "studio" and cfg["policy"]["kind"] == "mlp" and cfg["policy"]["preset"] == "nav_small"
    with pytest.raises(ValueError, match=r"scene='kitchenette' is unknown; use one of \['apartment'"):
        load_run_config(config, ["scene=kitchenette", f"out_dir={tmp_path}"], **words)
    with pytest.raises(ValueError, match=r"policy.preset='nav_tiny' is unknown; use one of \['nav', 'nav_small', 'paper', 'small'\]"):
        load_run_config(config, ["policy=nav_tiny", f"out_dir={tmp_path}"], **words)
    save_config(cfg, tmp_path / "config.json")
    with pytest.raises(ValueError, match="scene=apartment differs from the run's own studio"):
        load_run_config(config, ["resume=true", "scene=apartment", f"out_dir={tmp_path}"], **words)
