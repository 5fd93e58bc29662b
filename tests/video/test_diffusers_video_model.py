import json

import pytest
import torch

from torchrl_vg.expert_episode import ExpertEpisode
from torchrl_vg.video import DiffusersVideoModel
from torchrl_vg.video.diffusers_video_model import finetune_diffusers_video_model, tiny_pipeline
from tests._scripts import load_script

TASKS = ["open the door", "press the button"]
SVD = dict(pipeline_size=16)  # the tiny SVD's size (SVD's default is 576x1024)
# the tiny LTX pipeline's own sizes: LTX makes 8k + 1 frames, at multiples of 32 pixels
LTX = dict(pipeline_size=32, pipeline_frames=9, max_sequence_length=8)


def ramp_episode(n=12, size=32):
    """A demo whose frames brighten with time: frame i is grey level 20 i."""
    return ExpertEpisode((torch.arange(n) * 20).to(torch.uint8).view(n, 1, 1, 1).expand(n, 3, size, size).contiguous(), "t", TASKS[0])


@pytest.fixture(scope="module")
def svd_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("svd")
    tiny_pipeline("svd").save_pretrained(folder)
    return folder


@pytest.mark.parametrize("kind, options", [("svd", SVD), ("ltx", LTX)])
def test_plans_have_the_start_frames_size_and_the_plan_length(kind, options):
    model = DiffusersVideoModel(tiny_pipeline(kind), num_frames=4, num_inference_steps=2, **options)
    assert model.takes_prompt is (kind == "ltx")
    start = torch.randint(0, 256, (2, 3, 24, 40), dtype=torch.uint8)  # not the pipeline's size nor square
    plan = model.generate(start, TASKS, generator=torch.Generator().manual_seed(0))
    assert plan.shape == (2, 4, 3, 24, 40) and plan.dtype == torch.uint8
    again = model.generate(start, TASKS, generator=torch.Generator().manual_seed(0))
    assert torch.equal(plan, again)  # the generator fixes the plan
    assert model.generate(start, TASKS, num_frames=2).shape == (2, 2, 3, 24, 40)


def test_prompt_pipelines_get_the_task_texts():
    model = DiffusersVideoModel(tiny_pipeline("ltx"), num_frames=2, num_inference_steps=2, **LTX)
    start = torch.full((2, 3, 32, 32), 128, dtype=torch.uint8)
    one = model.generate(start, [TASKS[0]] * 2, generator=torch.Generator().manual_seed(0))
    other = model.generate(start, TASKS, generator=torch.Generator().manual_seed(0))
    assert torch.equal(one[0], other[0]) and not torch.equal(one[1], other[1])


def test_plan_frames_are_picked_evenly_after_the_start_frame():
    """A stand-in pipeline whose frame i is grey level 10 i: the plan is frames 2, 4, 6, 8 of 9."""

    class Counting:
        unet = torch.nn.Linear(1, 1)

        def __call__(self, image, num_frames, height=8, width=8, generator=None, output_type="pil", num_inference_steps=3):
            levels = torch.arange(num_frames).float().mul(10 / 255).view(1, num_frames, 1, 1, 1)
            return type("Out", (), {"frames": levels.expand(len(image), -1, 3, height, width)})()

        def to(self, *args, **kwargs):
            return self

        def set_progress_bar_config(self, **kwargs):
            pass

    Counting.unet.config = type("Config", (), {})()
    model = DiffusersVideoModel(Counting(), num_frames=4, pipeline_frames=9)
    plan = model.generate(torch.zeros(1, 3, 8, 8, dtype=torch.uint8), TASKS[:1])
    assert plan[0, :, 0, 0, 0].tolist() == [20, 40, 60, 80]


def test_bad_pipelines_and_sizes_are_refused():
    with pytest.raises(ValueError, match="not an image-to-video pipeline"):
        DiffusersVideoModel(type("TextOnly", (), {"__call__": lambda self, prompt: None})())
    with pytest.raises(ValueError, match="must be an int above num_frames=8"):
        DiffusersVideoModel(tiny_pipeline("svd"), num_frames=8, **SVD)
    with pytest.raises(ValueError, match="tasks must be a list of 1"):
        DiffusersVideoModel(tiny_pipeline("svd"), num_frames=2, **SVD).generate(torch.zeros(1, 3, 8, 8, dtype=torch.uint8), "open the door")


def test_from_pretrained_loads_a_local_folder_and_names_bad_ones(svd_folder, tmp_path):
    assert DiffusersVideoModel.from_pretrained(svd_folder).pipeline_size == (576, 1024)  # the pipeline's default
    model = DiffusersVideoModel.from_pretrained(svd_folder, num_frames=3, num_inference_steps=2, device="cpu", dtype=torch.float32, **SVD)
    assert type(model.pipeline).__name__ == "StableVideoDiffusionPipeline" and model.pipeline_size == (16, 16)
    assert model.generate(torch.zeros(1, 3, 32, 32, dtype=torch.uint8), TASKS[:1]).shape == (1, 3, 3, 32, 32)
    with pytest.raises(FileNotFoundError, match="no diffusers pipeline folder at"):
        DiffusersVideoModel.from_pretrained(tmp_path / "missing")
    with pytest.raises(FileNotFoundError, match="has no model_index.json"):
        DiffusersVideoModel.from_pretrained(tmp_path)
    (tmp_path / "model_index.json").write_text(json.dumps({"_class_name": "NoSuchPipeline", "unet": ["diffusers", "NoSuchModel"]}))
    with pytest.raises(ValueError, match="does not load as a diffusers pipeline"):
        DiffusersVideoModel.from_pretrained(tmp_path)


@pytest.mark.parametrize("kind, options", [("svd", SVD), ("ltx", LTX)])
def test_finetuning_changes_the_denoiser_only_and_generate_still_works(kind, options):
    model = DiffusersVideoModel(tiny_pipeline(kind), num_frames=3, num_inference_steps=2, **options)
    denoiser = {k: v.clone() for k, v in model.denoiser.state_dict().items()}
    vae = {k: v.clone() for k, v in model.pipeline.vae.state_dict().items()}
    stats = finetune_diffusers_video_model(model, [ramp_episode()], steps=3, batch_size=2, lr=1e-3, progress=False)
    assert stats["steps"] == 3 and torch.isfinite(torch.tensor(stats["loss"])) and stats["loss"] > 0
    assert any(not torch.equal(denoiser[k], v) for k, v in model.denoiser.state_dict().items())
    assert all(torch.equal(vae[k], v) for k, v in model.pipeline.vae.state_dict().items())  # frozen
    assert not model.denoiser.training and not any(p.requires_grad for p in model.denoiser.parameters())
    assert model.generate(torch.zeros(2, 3, 32, 32, dtype=torch.uint8), TASKS).shape == (2, 3, 3, 32, 32)


def test_finetuning_lowers_the_loss_on_one_clip():
    """The same clip and noise draws before and after 10 steps: the denoiser fits them better."""
    model = DiffusersVideoModel(tiny_pipeline("svd"), num_frames=3, **SVD)
    ep = ramp_episode(8, 16)
    start, frames = ep.frames[:1], ep.frames[1:].unsqueeze(0)

    def fixed_loss():
        with torch.no_grad():
            return model.loss(frames, start, TASKS[:1], generator=torch.Generator().manual_seed(1)).item()

    before = fixed_loss()
    finetune_diffusers_video_model(model, [ep], steps=10, batch_size=1, lr=1e-3, shift=0, first_frame_prob=1.0, progress=False)
    assert fixed_loss() < before


def test_finetuning_stops_at_its_time_budget():
    model = DiffusersVideoModel(tiny_pipeline("svd"), num_frames=3, **SVD)
    stats = finetune_diffusers_video_model(model, [ramp_episode()], steps=10**6, time_budget_s=0.3, batch_size=1, progress=False)
    assert 1 <= stats["steps"] < 10**6 and stats["seconds"] < 10


@pytest.mark.metaworld
def test_main_example_runs_with_a_pipeline_from_a_folder(svd_folder, tmp_path):
    example = load_script("examples/metaworld_door_open.py")
    with pytest.raises(ValueError, match="no diffusers pipeline there"):
        example.main(["preset=smoke", f"video=diffusers:{tmp_path / 'missing'}", f"out_dir={tmp_path / 'a'}"])
    words = ["preset=smoke", f"video=diffusers:{svd_folder}", "video.model_size=16", "video.num_inference_steps=2", "train.iterations=4", "eval.n_episodes=1",
             f"out_dir={tmp_path / 'run'}"]
    example.main(words)
    summary = json.loads((tmp_path / "run" / "results.json").read_text())
    assert summary["exploration"]["open the door"]["video_episodes"] == 1  # iteration 3: planned by the pipeline at 16x16
    assert [h["iteration"] for h in summary["history"]] == [0, 4]


@pytest.mark.metaworld
def test_the_finetuning_example_tunes_a_saved_pipeline_on_recorded_demos(svd_folder, tmp_path):
    """examples/finetune_video_pipeline.py: real door-open demo frames in, a saved pipeline out that loads and plans."""
    example = load_script("examples/finetune_video_pipeline.py")
    with pytest.raises(ValueError, match="run.pipeline is not set"):
        example.main([f"run.out_dir={tmp_path / 'none'}"])
    out = tmp_path / "tuned"
    stats = example.main([f"run.pipeline={svd_folder}", f"run.out_dir={out}", "demos.n_episodes=1", "demos.image_size=32",
                          "model.pipeline_size=16", "train.steps=2", "train.batch_size=1", "train.lr=1e-3"])
    assert stats["steps"] == 2 and stats["loss"] > 0 and json.loads((out / "finetune.json").read_text())["steps"] == 2
    base, tuned = (DiffusersVideoModel.from_pretrained(f, num_frames=3, pipeline_size=16, num_inference_steps=2) for f in (svd_folder, out))
    assert any(not torch.equal(a, b) for a, b in zip(base.denoiser.state_dict().values(), tuned.denoiser.state_dict().values()))
    assert tuned.generate(torch.zeros(1, 3, 32, 32, dtype=torch.uint8), ["open the door"]).shape == (1, 3, 3, 32, 32)
    with pytest.raises(FileExistsError, match="already holds a pipeline"):
        example.main([f"run.pipeline={svd_folder}", f"run.out_dir={out}"])


def test_a_saved_pipeline_plans_at_video_model_size_even_when_it_is_the_env_s(svd_folder):
    """video=diffusers:<folder> video.model_size=S plans at S, also when S is env.image_size (not at the pipeline's default)."""
    from torchrl_vg.experiment.video_models import make_video_model

    video = {"model": f"diffusers:{svd_folder}", "model_size": 32, "edit": None, "reference_plan": False, "num_inference_steps": 2,
             "precision": "fp32", "consensus": 1, "closed_loop": False}
    model = make_video_model({"video": video, "env": {"image_size": 32, "camera": "corner"}})
    assert model.pipeline_size == (32, 32)
