import json
from pathlib import Path

import pytest
import torch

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


@pytest.fixture(scope="module")
def susie_cache(tmp_path_factory):
    """A ``video.kind=susie`` model trained once by the config's words (smoke: 3 s on 2 recorded demos at 32x32)."""
    tmp = tmp_path_factory.mktemp("susie")
    cfg = _cfg(tmp, "video.kind=susie", "video.subgoal_steps=[4,6]", "video.num_inference_steps=2")
    return tmp, cfg, make_video_model(cfg)


def test_video_kind_susie_trains_a_subgoal_image_model_once_and_caches_it(susie_cache, caplog):
    from torchrl_vg.video import SubgoalImageModel

    tmp, cfg, model = susie_cache
    cached = trained_video_dir(cfg)
    assert cached.name == "door-open-v3_susie4-6_small_32px_0.05min" and (cached / "subgoal_image_model.pt").is_file()
    assert isinstance(model, SubgoalImageModel) and model.subgoal_steps == (4, 6) and not model.replan_each_subgoal
    trained = json.loads((cached / "trained.json").read_text())
    assert trained["kind"] == "susie" and trained["subgoal_steps"] == [4, 6]
    plan = model.generate(torch.zeros(1, 3, 32, 32, dtype=torch.uint8), ["open the door"])
    assert plan.shape == (1, 7, 3, 32, 32) and plan.dtype == torch.uint8
    with caplog.at_level("INFO"):
        again = make_video_model(cfg)  # reused, not trained again
    assert "reusing" in caplog.text and isinstance(again, SubgoalImageModel)
    with pytest.raises(ValueError, match=r"trained with other lr=0.0001: pass video.lr=0.0001 to use it"):
        make_video_model(_with(cfg, lr=0.002))
    assert trained_video_dir(_with(cfg, kind="video")).name == "door-open-v3_small_32px_0.05min"  # the video kind's name as before


def _with(cfg, **video):
    return {**cfg, "video": {**cfg["video"], **video}}


def test_a_susie_checkpoint_as_video_model_loads_as_one_resized_and_closed_loop(susie_cache):
    from torchrl_vg.envs.transforms import VideoSubgoalTransform
    from torchrl_vg.video import ResizedVideoModel, SubgoalImageModel

    _, cfg, _ = susie_cache
    ckpt = str(trained_video_dir(cfg) / "subgoal_image_model.pt")
    model = make_video_model(_with(cfg, model=ckpt, kind="video"))  # recognised by its checkpoint, whatever video.kind says
    assert isinstance(model, SubgoalImageModel) and model.editor.num_inference_steps == 2
    env64 = {**cfg, "env": {**cfg["env"], "image_size": 64}}
    wrapped = make_video_model(_with(env64, model=ckpt, closed_loop=True, model_size=32))
    assert isinstance(wrapped, ResizedVideoModel) and isinstance(wrapped.model, SubgoalImageModel)
    assert wrapped.generate(torch.zeros(1, 3, 64, 64, dtype=torch.uint8), ["open the door"], num_frames=2).shape == (1, 2, 3, 64, 64)
    assert VideoSubgoalTransform(wrapped).replan_each_subgoal and not VideoSubgoalTransform(model).replan_each_subgoal


def test_susie_refuses_video_model_options_before_any_training(tmp_path):
    for word, match in (("video.refine_every=5", "video.refine_every=5 is for video models"), ("video.edit=0.5", "video.edit=0.5 is for video"),
                        ("video.reference_plan=true", "video.reference_plan=True is for video models")):
        with pytest.raises(ValueError, match=match):
            make_video_model(_cfg(tmp_path, "video.kind=susie", word))
    with pytest.raises(ValueError, match="video.kind='sussie' is unknown; use video"):
        make_video_model(_cfg(tmp_path, "video.kind=sussie"))
    assert not any(tmp_path.iterdir())  # no demos recorded, nothing trained


def test_video_consensus_wraps_the_plans_and_the_refiner_and_workers_still_find_the_diffusion_model(tmp_path, caplog):
    from torchrl_vg.modules import PolicyEMA
    from torchrl_vg.video import AVDCVideoModel, ConsensusVideoModel, ResizedVideoModel
    from torchrl_vg.video.refine import trainable_video_model
    from torchrl_vg.video.training import save_video_model
    from torchrl_vg.video_model import video_module

    tiny = AVDCVideoModel("tiny", image_size=16, num_frames=2, text_encoder=lambda texts: torch.ones(len(texts), 1, 384))
    path = tmp_path / "video_model.pt"
    save_video_model(tiny, PolicyEMA(tiny), torch.optim.Adam(tiny.parameters()), 0, path)
    cfg = _cfg(tmp_path, f"video={path}", "video.model_size=16", "video.consensus=3", "video.num_inference_steps=2")
    model = make_video_model(cfg)
    assert isinstance(model, ConsensusVideoModel) and model.samples == 3 and isinstance(model.model, ResizedVideoModel)
    assert model.generate(torch.zeros(1, 3, 32, 32, dtype=torch.uint8), ["open the door"]).shape == (1, 2, 3, 32, 32)
    inner = trainable_video_model(model)  # what video.refine_every fine-tunes, and what a sync hands the workers
    assert isinstance(inner, AVDCVideoModel) and video_module(model) is inner
    assert not isinstance(make_video_model(_cfg(tmp_path, f"video={path}", "video.model_size=16")), ConsensusVideoModel)  # 1: the paper's
    for bad in (0, 2):
        with pytest.raises(ValueError, match=rf"video.consensus={bad} must be 1 \(one plan, the paper's\) or an int >= 3"):
            make_video_model(_cfg(tmp_path, "video=oracle", f"video.consensus={bad}"))
    with caplog.at_level("WARNING"):
        make_video_model(_cfg(tmp_path, "video=oracle", "video.consensus=3"))
    assert any("OracleVideoModel has no network that samples" in r.getMessage() for r in caplog.records)


def test_object_navigation_records_its_targets_demos_once_for_retrieval_and_plans_with_its_oracle(tmp_path):
    pytest.importorskip("miniworld")
    from torchrl_vg.config import load_experiment_config
    from torchrl_vg.envs.objectnav import ObjectNavOracle
    from torchrl_vg.experiment.demo_cache import demo_episodes

    config = CONFIG.parent / "objectnav.yaml"
    cfg = load_experiment_config(config, ["run.preset=smoke", "video.model=nearest", f"video.cache_dir={tmp_path}", "env.image_size=16"],
                                 shorthands={})
    model = make_video_model(cfg)
    demo_dir = tmp_path / "objectnav_studio_demos_16px"
    assert nearest_demo_dir(cfg) == demo_dir and len(list(demo_dir.glob("*.npz"))) == 3  # one per target (demos.n_episodes=1)
    start = demo_episodes(cfg, demo_dir)[0]  # read back, not recorded again
    plan = model.generate(start.frames[:1], [start.task_text])
    assert plan.dtype == torch.uint8 and plan.shape[-3:] == (3, 16, 16)
    (demo_dir / "studio_medkit_0000.npz").unlink()
    with pytest.raises(ValueError, match=r"holds no demos of \['studio/medkit'\]: delete the folder"):
        demo_episodes(cfg, demo_dir)
    assert isinstance(make_video_model({**cfg, "video": {**cfg["video"], "model": "oracle"}}), ObjectNavOracle)
    assert trained_video_dir({**cfg, "video": {**cfg["video"], "model": "trained"}}).name.startswith("objectnav_studio_")
