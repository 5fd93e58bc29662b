"""Marks doctests by the real envs they build, as the tests are marked: ``metaworld`` for Meta-World
(and the MuJoCo kitchen), ``slow`` and skipped without LIBERO for LIBERO.

Doctests cannot carry pytest markers, so ``pytest -m "not metaworld"`` would still run them; this
hook marks them by what their examples call.
"""

import importlib.util

import pytest

_REAL_ENV_CALLS = (
    "make_metaworld_env",
    "make_metaworld_gym_env",
    "make_kitchen_env",
    "record_expert_episodes",
    "OracleVideoModel(",
    "ScriptedExpertPolicy(",
)
_LIBERO_CALLS = ("make_libero_env(", "libero_task_names(")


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
