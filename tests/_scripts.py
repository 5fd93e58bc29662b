"""Loads the repository's scripts (bench/, examples/) as modules, for in-process tests of their functions."""

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def load_script(relative: str):
    """The script at ``ROOT / relative`` as a fresh module, to call its functions in-process.

    Examples:
        >>> load_script("bench/video_quality.py").plan_progress.__name__
        'plan_progress'
    """
    path = ROOT / relative
    if str(path.parent) not in sys.path:  # as when it runs as a script: its folder's helpers (bench/_example.py) import
        sys.path.insert(0, str(path.parent))
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
