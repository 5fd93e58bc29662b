"""Evaluation: success rates with video-model plans (in this process or on worker processes), summaries over seeds, curves, comparison tables."""

from torchrl_vg.evaluation.comparison_table import comparison_rows, write_comparison_table
from torchrl_vg.evaluation.evaluation_workers import EpisodeEvaluator, EvaluationWorkers
from torchrl_vg.evaluation.evaluate import evaluate, evaluate_tasks, mean_std, plot_success_curves

__all__ = ["EpisodeEvaluator", "EvaluationWorkers", "comparison_rows", "evaluate", "evaluate_tasks", "mean_std", "plot_success_curves", "write_comparison_table"]
