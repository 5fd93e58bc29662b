"""Evaluation: success rates with video-model plans, summaries over seeds, curves."""

from torchrl_vg.evaluation.evaluate import evaluate, evaluate_tasks, mean_std, plot_success_curves

__all__ = ["evaluate", "evaluate_tasks", "mean_std", "plot_success_curves"]
