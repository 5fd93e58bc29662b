"""Exploration policies: chunk-level random exploration for bootstrapping (continuous and discrete)."""

from torchrl_vg.exploration.chunked_random_policy import ChunkedRandomPolicy, DiscreteChunkedRandomPolicy

__all__ = ["ChunkedRandomPolicy", "DiscreteChunkedRandomPolicy"]
