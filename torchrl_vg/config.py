"""Flat YAML configs with ``section.key=value`` command-line overrides.

A config is a YAML mapping of sections (``env``, ``demos``, ...) whose keys mirror the arguments of
the ``make_*`` helpers they feed. Overrides are words like ``env.image_size=64``; values are parsed
as YAML (``64`` is an int, ``[64, 96]`` a list, ``null`` is ``None``). Unknown sections or keys are
errors that list the valid ones, so a typo never passes silently. ``-h`` / ``--help`` among the words
prints the config file (its comments document the keys) and exits.

Why not OmegaConf (TorchRL's sota-implementations use it through hydra): its dotlist and struct-mode
merge would replace :func:`apply_overrides` only (presets, ablations, shorthand words and a resumed
run's fixed keys stay ours), at the price of a dependency that torchrl does not need, and its errors
are three lines ending in ``object_type=dict`` that do not list the valid keys. Ours are one line that
names the word, suggests the closest key and lists them all.
"""

from __future__ import annotations

import copy
import difflib
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml


HELP_WORDS = ("-h", "--help")


def exit_with_help(path: str | Path, argv: Sequence[str]) -> None:
    """If ``argv`` asks for help (``-h``/``--help``), prints the config file ``path`` and exits (status 0).

    The configs start with their command-line words and comment their keys, so the file is the help.

    Examples:
        >>> import tempfile, pathlib
        >>> with tempfile.TemporaryDirectory() as d:
        ...     p = pathlib.Path(d) / "c.yaml"
        ...     _ = p.write_text("env:\\n  image_size: 64   # pixels\\n")
        ...     exit_with_help(p, ["env.image_size=32"])  # no help asked: returns
        ...     try:
        ...         exit_with_help(p, ["--help"])
        ...     except SystemExit as stop:
        ...         print("status", stop.code)  # doctest: +ELLIPSIS
        options (set any as section.key=value): ...c.yaml
        <BLANKLINE>
        env:
          image_size: 64   # pixels
        <BLANKLINE>
        status 0
    """
    if any(word in HELP_WORDS for word in argv):
        sys.stdout.write(f"options (set any as section.key=value): {path}\n\n{Path(path).read_text()}\n")
        raise SystemExit(0)


def load_config(path: str | Path, overrides: Sequence[str] = ()) -> dict[str, Any]:
    """Loads a YAML config and applies ``section.key=value`` overrides (``--help``: see :func:`exit_with_help`).

    Examples:
        >>> import tempfile, pathlib
        >>> with tempfile.TemporaryDirectory() as d:
        ...     p = pathlib.Path(d) / "c.yaml"
        ...     _ = p.write_text("env:\\n  task: door-open-v3\\n  image_size: 128\\n")
        ...     load_config(p, ["env.image_size=64"])
        {'env': {'task': 'door-open-v3', 'image_size': 64}}
    """
    exit_with_help(path, overrides)
    with open(path) as f:
        config = yaml.safe_load(f) or {}
    if not isinstance(config, Mapping):
        raise ValueError(f"{path} must hold a mapping of sections, got {type(config).__name__}")
    return apply_overrides(config, overrides)


def load_experiment_config(
    path: str | Path,
    argv: Sequence[str] = (),
    *,
    shorthands: Mapping[str, str],
    choose_preset: Any = None,
    saved: Mapping[str, Any] | None = None,
    fixed: Sequence[str] = (),
) -> dict[str, Any]:
    """Loads an experiment config with presets, ablations and short command-line words.

    The YAML holds sections plus two special ones: ``presets`` (name -> ``{"section.key": value}``)
    and ``ablations`` (the same). Words of ``argv`` are ``section.key=value`` overrides or
    ``word=value`` shorthands (``shorthands`` maps ``word`` to ``section.key``, e.g. ``preset`` to
    ``run.preset``). Order: the YAML, then the chosen preset, then the ablation, then the words.
    The preset ``auto`` is replaced by ``choose_preset()``.

    ``saved`` is the config a run was started with (a resumed or re-scored run): it replaces the
    YAML, the preset and the ablation (keys the YAML has gained since keep their YAML values), and
    the words apply on top; a word that changes the saved preset or ablation, or one of the
    ``fixed`` ``"section.key"`` keys (what the saved weights were built for, e.g. ``env.image_size``), is an error.
    ``-h`` / ``--help`` prints the file and exits (:func:`exit_with_help`).

    Examples:
        >>> import tempfile, pathlib
        >>> text = "run: {preset: small, ablation: none}\\nenv: {image_size: 128}\\n" + (
        ...     "presets: {small: {env.image_size: 64}}\\nablations: {none: {}}\\n")
        >>> with tempfile.TemporaryDirectory() as d:
        ...     p = pathlib.Path(d) / "c.yaml"
        ...     _ = p.write_text(text)
        ...     cfg = load_experiment_config(p, ["preset=small"], shorthands={"preset": "run.preset", "ablation": "run.ablation"})
        >>> cfg["env"]["image_size"], "presets" in cfg
        (64, False)
    """
    exit_with_help(path, argv)
    with open(path) as f:
        config = yaml.safe_load(f) or {}
    presets, ablations = config.pop("presets", {}) or {}, config.pop("ablations", {}) or {}
    words = []
    for word in argv:
        name = word.split("=", 1)[0]
        if "." not in name:
            if name not in shorthands:
                raise ValueError(f"argument {word!r}: unknown word {name!r}; use section.key=value or one of {sorted(shorthands)}")
            word = f"{shorthands[name]}={word.split('=', 1)[1] if '=' in word else ''}"
        words.append(word)
    if saved is not None:
        out = apply_overrides(with_defaults(saved, config), words)
        for key in ("preset", "ablation"):
            if out["run"].get(key) != saved.get("run", {}).get(key):
                raise ValueError(
                    f"{key}={out['run'].get(key)!r} differs from the run's own {key} ({saved.get('run', {}).get(key)!r}, in its "
                    "config.json): a run keeps its preset and ablation; drop the word or use another out_dir"
                )
        for dotted in fixed:
            section, key = dotted.split(".", 1)
            if key in saved.get(section, {}) and out[section][key] != saved[section][key]:
                raise ValueError(f"{dotted}={out[section][key]!r} differs from the run's own {saved[section][key]!r} (in its config.json): "
                                 f"its checkpoint was built with that; drop the word or use another out_dir")
        return out
    plain = apply_overrides(config, words)  # validates every word once, and tells the preset
    preset = plain["run"]["preset"]
    if preset == "auto" and choose_preset is not None:
        preset = choose_preset()
    if preset not in presets:
        raise ValueError(f"preset={preset!r} is unknown; presets: {sorted(presets)}")
    ablation = plain["run"].get("ablation", "none")
    if ablation not in ablations:
        raise ValueError(f"ablation={ablation!r} is unknown; ablations: {sorted(ablations)}")
    out = apply_overrides(config, _staged(presets[preset]) + _staged(ablations[ablation]) + words)
    out["run"]["preset"] = preset
    return out


def config_defaults(path: str | Path) -> dict[str, Any]:
    """A config file's base values, without its presets and ablations: what a key that a saved run config lacks
    stands for (the behaviour before the key existed).

    Examples:
        >>> import tempfile, pathlib
        >>> p = pathlib.Path(tempfile.mkdtemp()) / "c.yaml"
        >>> _ = p.write_text("train: {compile: false}\\npresets: {paper: {train.compile: auto}}\\n")
        >>> config_defaults(p)
        {'train': {'compile': False}}
    """
    with open(path) as f:
        config = yaml.safe_load(f) or {}
    config.pop("presets", None), config.pop("ablations", None)
    return config


def with_defaults(saved: Mapping[str, Any], defaults: Mapping[str, Any]) -> dict[str, Any]:
    """A saved run config completed by a config file's base values (:func:`config_defaults`): the keys it lacks were added
    to the file after the run started, and their base values are what the code did before each key existed (a preset's
    newer value would change a run mid-way). A copy; neither argument is changed.

    Examples:
        >>> with_defaults({"train": {"lr": 0.001}}, {"train": {"lr": 0.0001, "compile": False}, "log": {"wandb": "offline"}})
        {'train': {'lr': 0.001, 'compile': False}, 'log': {'wandb': 'offline'}}
    """
    merged = copy.deepcopy(dict(defaults))
    for section, values in saved.items():
        merged[section] = {**merged.get(section, {}), **copy.deepcopy(dict(values))} if isinstance(values, Mapping) else copy.deepcopy(values)
    return merged


def _staged(overrides: Mapping[str, Any]) -> list[str]:
    """A preset's or ablation's ``{"section.key": value}`` as ``section.key=value`` words."""
    return [f"{k}={yaml.safe_dump(v, default_flow_style=True).strip().removesuffix('...').strip()}" for k, v in overrides.items()]


def _closest(name: str, valid) -> str:
    match = difflib.get_close_matches(name, [str(v) for v in valid], n=1)
    return f" (did you mean {match[0]!r}?)" if match else ""


#: a number in exponent form, which YAML 1.1 (PyYAML) reads as a string unless it has a dot and a signed exponent
_EXPONENT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def apply_overrides(config: Mapping[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Returns a copy of ``config`` with ``section.key=value`` words applied.

    Examples:
        >>> apply_overrides({"env": {"image_size": 128}}, ["env.image_size=[64, 96]"])
        {'env': {'image_size': [64, 96]}}
        >>> apply_overrides({"train": {"lr": 0.0001, "steps": 10}}, ["train.lr=1e-3", "train.steps=1e5"])  # YAML 1.1: strings
        {'train': {'lr': 0.001, 'steps': 100000}}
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
            raise ValueError(f"override {word!r}: unknown section {section!r}{_closest(section, out)}; sections: {sorted(out)}")
        if not isinstance(out[section], dict) or key not in out[section]:
            valid = sorted(out[section]) if isinstance(out[section], dict) else []
            raise ValueError(f"override {word!r}: unknown key {key!r} in {section!r}{_closest(key, valid)}; keys: {valid}")
        if not raw.strip():
            raise ValueError(f"override {word!r} has no value: write {dotted}=<value> ({dotted}=null to unset it)")
        value = yaml.safe_load(raw)
        old = out[section][key]
        if isinstance(value, str) and isinstance(old, (int, float)) and not isinstance(old, bool) and _EXPONENT.fullmatch(value):
            number = float(value)  # a number's key given 1e-3 or 1e5 (YAML 1.1's floats need a dot and a signed exponent)
            value = int(number) if isinstance(old, int) and number.is_integer() else number
        if isinstance(out[section][key], list) and isinstance(value, str):  # tasks=door-open-v3 would be iterated by letter
            raise ValueError(f"override {word!r}: {dotted} takes a list; write {dotted}=[{raw}]")
        out[section][key] = value
    return out
