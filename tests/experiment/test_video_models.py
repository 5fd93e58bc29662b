import json
from pathlib import Path

import pytest

from torchrl_vg.experiment import load_run_config, make_video_model, nearest_demo_dir, trained_video_dir

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "metaworld_door_open.yaml"


def _cfg(tmp_path, *words):
    return load_run_config(CONFIG, ["preset=smoke", "video=trained", f"video.cache_dir={tmp_path}", f"out_dir={tmp_path / 'run'}", *words])


def test_a_cached_model_trained_with_other_options_is_refused_with_the_words_that_reuse_it(tmp_path):
    cfg = _cfg(tmp_path, "video.lr=0.002")
    cached = trained_video_dir(cfg)
    assert cached.parent == tmp_path and cached.name == "door-open-v3_small_32px_0.05min"
    cached.mkdir()
    options = {"preset": "small", "residual": False, "prediction_type": "v_prediction", "reference_plan": False, "first_frame_prob": 0.0,
               "minutes": 0.05, "batch_size": 8, "lr": 0.0001, "text_encoder": "minilm", "image_size": 32}
    (cached / "trained.json").write_text(json.dumps(options))
    with pytest.raises(ValueError, match=r"trained with other lr=0.0001: pass video.lr=0.0001 to use it, delete the folder"):
        make_video_model(cfg)


def test_plans_at_an_own_size_are_refused_for_edits_before_any_training(tmp_path):
    with pytest.raises(ValueError, match="video.model_size=16 plans at its own size, which video.edit and reference_plan models do not"):
        make_video_model(_cfg(tmp_path, "video.model_size=16", "video.edit=0.5"))
    assert not any(tmp_path.iterdir())  # no demos recorded, nothing trained
    assert trained_video_dir(_cfg(tmp_path, "video.model_size=16")).name.endswith("_32px_at16_0.05min")


def test_retrieval_reads_a_trained_model_s_own_demos_when_it_has_them(tmp_path):
    cfg = _cfg(tmp_path, "video.edit=0.5")
    assert nearest_demo_dir(cfg) == tmp_path / "door-open-v3_demos_32px"  # none yet: the task's cache
    own = trained_video_dir(cfg) / "demos"
    own.mkdir(parents=True)
    (own / "episode_0.npz").write_bytes(b"")
    assert nearest_demo_dir(cfg) == own
    assert nearest_demo_dir(_cfg(tmp_path, "video.edit_demos=my/demos")) == Path("my/demos")
