"""Marks the doctests that build real Meta-World (or MuJoCo kitchen) envs with ``metaworld``.

Doctests cannot carry pytest markers, so ``pytest -m "not metaworld"`` would still run them; this
hook marks them by what their examples call.
"""

import pytest

_REAL_ENV_CALLS = (
    "make_metaworld_env",
    "make_metaworld_gym_env",
    "make_kitchen_env",
    "record_expert_episodes",
    "OracleVideoModel(",
    "ScriptedExpertPolicy(",
)


def pytest_collection_modifyitems(items):
    for item in items:
        if isinstance(item, pytest.DoctestItem):
            source = "".join(example.source for example in item.dtest.examples)
            if any(call in source for call in _REAL_ENV_CALLS):
                item.add_marker(pytest.mark.metaworld)
