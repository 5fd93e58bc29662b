"""A run of the main example as library parts: its config, its folder, its cached demos and video models, the policy
factory and every part of Algorithm 1 built from the config's sections."""

from torchrl_vg.experiment.components import Experiment, make_experiment, make_loggers, steps_per_subgoal
from torchrl_vg.experiment.demo_cache import demo_episodes
from torchrl_vg.experiment.eval_only import score_checkpoint
from torchrl_vg.experiment.objectnav_experiment import OBJECTNAV_WORDS, make_objectnav_experiment
from torchrl_vg.experiment.policy import POLICY_KINDS, Policy, make_policy
from torchrl_vg.experiment.run_config import FIXED_ON_RESUME, SHORTHANDS, check_run_config, load_run_config, save_config
from torchrl_vg.experiment.run_folder import RunFolder
from torchrl_vg.experiment.reusable_run import check_reusable, run_or_reuse
from torchrl_vg.experiment.video_models import make_video_model, nearest_demo_dir, oracle_video_model, own_size, trained_video_dir

__all__ = [
    "FIXED_ON_RESUME",
    "OBJECTNAV_WORDS",
    "POLICY_KINDS",
    "SHORTHANDS",
    "Experiment",
    "Policy",
    "RunFolder",
    "check_reusable",
    "check_run_config",
    "demo_episodes",
    "load_run_config",
    "make_experiment",
    "make_loggers",
    "make_objectnav_experiment",
    "make_policy",
    "make_video_model",
    "nearest_demo_dir",
    "oracle_video_model",
    "own_size",
    "run_or_reuse",
    "save_config",
    "score_checkpoint",
    "steps_per_subgoal",
    "trained_video_dir",
]
