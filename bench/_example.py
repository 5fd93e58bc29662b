"""Loads ``examples/metaworld_door_open.py`` as a module, for the benches that run it (learning, grounding_gap)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def load_example():
    """The main example as a fresh module: its ``main(words)`` runs or scores a run in-process."""
    spec = importlib.util.spec_from_file_location("metaworld_door_open", ROOT / "examples" / "metaworld_door_open.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    return example
