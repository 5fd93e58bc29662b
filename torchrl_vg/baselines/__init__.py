"""Baselines: trained on expert demonstrations with actions (BC, GCBC, DP BC, DP GCBC, multi-task BC), and AVDC's
action-free controller that reads actions off a video plan through dense correspondences."""

from torchrl_vg.baselines.avdc import AVDCPolicy, PlanCache
from torchrl_vg.baselines.behaviour_cloning import BASELINES, MULTI_TASK_BASELINES, Baseline, WithTaskId, curve_flattened, demo_replay_buffer, make_baseline, train_baseline

__all__ = ["AVDCPolicy", "BASELINES", "MULTI_TASK_BASELINES", "Baseline", "WithTaskId", "PlanCache", "curve_flattened", "demo_replay_buffer", "make_baseline", "train_baseline"]
