import pytest

from torchrl_vg.experiment.eval_only import eval_only_folder


@pytest.mark.parametrize(
    ("video", "edit", "name"),
    [
        ("oracle", None, "oracle"),
        ("nearest:runs/cache/door-open-v3_demos_64px", None, "nearest-door-open-v3_demos_64px"),
        ("runs/video_models/m/video_model.pt", 1.0, "m_edit1"),
        ("avdc:ckpts/metaworld/model-24.pt", None, "metaworld-model-24"),
    ],
)
def test_the_folder_names_the_protocol_and_the_plans(video, edit, name):
    cfg = {"run": {"out_dir": "runs/x"}, "video": {"model": video, "edit": edit},
           "eval": {"steps_per_subgoal": [32, 48], "max_episode_steps": 336, "n_episodes": 10, "seed": 7}}
    folder = eval_only_folder(cfg, 12)
    assert folder.parent.as_posix() == "runs/x/eval_only" and folder.name == f"iter_000012_32-48x336_10ep_seed7_{name}"


@pytest.mark.parametrize(("extra", "suffix"), [({}, ""), ({"closed_loop": False, "consensus": 1}, ""), ({"closed_loop": True}, "_closed"),
                                              ({"closed_loop": True, "consensus": 4}, "_closed_consensus4")])
def test_the_folder_names_how_the_plans_are_made(extra, suffix):
    cfg = {"run": {"out_dir": "runs/x"}, "video": {"model": "trained", "edit": None, **extra},
           "eval": {"steps_per_subgoal": 40, "max_episode_steps": 336, "n_episodes": 25, "seed": 1000}}
    assert eval_only_folder(cfg, 5).name == f"iter_000005_40x336_25ep_seed1000_trained{suffix}"


@pytest.mark.parametrize(("policy", "suffix"), [({"kind": "diffusion", "timestep_spacing": "trailing"}, "_trailing"),
                                              ({"kind": "diffusion", "timestep_spacing": "leading"}, "_leading"),
                                              ({"kind": "mlp", "timestep_spacing": "leading"}, ""), ({}, "")])
def test_the_folder_names_how_the_diffusion_policy_samples(policy, suffix):
    cfg = {"run": {"out_dir": "runs/x"}, "video": {"model": "oracle", "edit": None}, "policy": policy,
           "eval": {"steps_per_subgoal": 40, "max_episode_steps": 336, "n_episodes": 25, "seed": 1000}}
    assert eval_only_folder(cfg, 5).name == f"iter_000005_40x336_25ep_seed1000_oracle{suffix}"
