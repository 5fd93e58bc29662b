"""Exploration policies: chunk-level random exploration for bootstrapping."""

from torchrl_vg.exploration.chunked_random_policy import ChunkedRandomPolicy

__all__ = ["ChunkedRandomPolicy"]
