"""Baselines trained on expert demonstrations with actions (BC, GCBC, DP BC, DP GCBC)."""

from torchrl_vg.baselines.behaviour_cloning import BASELINES, Baseline, demo_replay_buffer, make_baseline, train_baseline

__all__ = ["BASELINES", "Baseline", "demo_replay_buffer", "make_baseline", "train_baseline"]
