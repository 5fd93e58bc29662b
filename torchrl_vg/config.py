"""Flat YAML configs with ``section.key=value`` command-line overrides.

A config is a YAML mapping of sections (``env``, ``demos``, ...) whose keys mirror the arguments of
the ``make_*`` helpers they feed. Overrides are words like ``env.image_size=64``; values are parsed
as YAML (``64`` is an int, ``[64, 96]`` a list, ``null`` is ``None``). Unknown sections or keys are
errors that list the valid ones, so a typo never passes silently.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml


def load_config(path: str | Path, overrides: Sequence[str] = ()) -> dict[str, Any]:
    """Loads a YAML config and applies ``section.key=value`` overrides.

    Examples:
        >>> import tempfile, pathlib
        >>> with tempfile.TemporaryDirectory() as d:
        ...     p = pathlib.Path(d) / "c.yaml"
        ...     _ = p.write_text("env:\\n  task: door-open-v3\\n  image_size: 128\\n")
        ...     load_config(p, ["env.image_size=64"])
        {'env': {'task': 'door-open-v3', 'image_size': 64}}
    """
    with open(path) as f:
        config = yaml.safe_load(f) or {}
    if not isinstance(config, Mapping):
        raise ValueError(f"{path} must hold a mapping of sections, got {type(config).__name__}")
    return apply_overrides(config, overrides)


def apply_overrides(config: Mapping[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Returns a copy of ``config`` with ``section.key=value`` words applied.

    Examples:
        >>> apply_overrides({"env": {"image_size": 128}}, ["env.image_size=[64, 96]"])
        {'env': {'image_size': [64, 96]}}
    """
    out = copy.deepcopy(dict(config))
    for word in overrides:
        if "=" not in word:
            raise ValueError(f"override {word!r} must look like section.key=value")
        dotted, raw = word.split("=", 1)
        parts = dotted.split(".")
        if len(parts) != 2:
            raise ValueError(f"override {word!r} must name one section and one key: section.key=value")
        section, key = parts
        if section not in out:
            raise ValueError(f"override {word!r}: unknown section {section!r}; sections: {sorted(out)}")
        if not isinstance(out[section], dict) or key not in out[section]:
            valid = sorted(out[section]) if isinstance(out[section], dict) else []
            raise ValueError(f"override {word!r}: unknown key {key!r} in {section!r}; keys: {valid}")
        out[section][key] = yaml.safe_load(raw)
    return out
