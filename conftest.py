"""Marks doctests by the real envs they build, as the tests are marked: ``metaworld`` for Meta-World
(and the MuJoCo kitchen), ``slow`` and skipped without LIBERO for LIBERO.

Doctests cannot carry pytest markers, so ``pytest -m "not metaworld"`` would still run them; this
hook marks them by what their examples call.
"""

import importlib.util
import os

import pytest

# Under pytest-xdist (`-n auto`, one worker per core) each worker gets its share of the cores: torch's
# default of one thread per core in every worker would oversubscribe them. Set before torch is imported,
# so that the env workers and example scripts that tests start inherit it too.
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
if _WORKERS > 1:
    os.environ.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // _WORKERS)))

_REAL_ENV_CALLS = (
    "make_metaworld_env",
    "make_metaworld_gym_env",
    "make_kitchen_env",
    "record_expert_episodes",
    "OracleVideoModel(",
    "ScriptedExpertPolicy(",
)
_LIBERO_CALLS = ("make_libero_env(", "libero_task_names(", "record_libero_demos(")


def pytest_collection_modifyitems(items):
    for item in items:
        if isinstance(item, pytest.DoctestItem):
            source = "".join(example.source for example in item.dtest.examples)
            if any(call in source for call in _REAL_ENV_CALLS):
                item.add_marker(pytest.mark.metaworld)
            if any(call in source for call in _LIBERO_CALLS):
                item.add_marker(pytest.mark.slow)  # a LIBERO env takes ~10 s to build
                if importlib.util.find_spec("libero") is None:
                    item.add_marker(pytest.mark.skip(reason="LIBERO is not installed: pip install 'torchrl_vg[libero]'"))
