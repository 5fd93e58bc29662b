"""The README's "Compose it yourself" block runs, at the smoke preset's sizes."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"
# the block's numbers -> the smoke preset's (each must be in the block: a README edit that drops one fails here)
SMALLER = [
    ("image_size=64", "image_size=32"), ("goal_size=32", "goal_size=16"), ("max_episode_steps=120", "max_episode_steps=24"),
    ("max_episode_steps=336", "max_episode_steps=30"), ('"random": 120, "video": 336', '"random": 24, "video": 30'),
    ('"random": 300, "video": 300', '"random": 10, "video": 10'), ("episode_steps=120", "episode_steps=24"),
    ("video_episode_steps=336", "video_episode_steps=30"), ("n_random_init=100", "n_random_init=2"), ("n_random_extra=5", "n_random_extra=1"),
    ("random_every=250", "random_every=4"), ("video_every=100", "video_every=3"), ("steps_per_subgoal=(32, 48)", "steps_per_subgoal=6"),
    ("n_episodes=25", "n_episodes=1"), ("max_steps=336", "max_steps=30"), ("steps_per_subgoal=40", "steps_per_subgoal=6"),
    ("warm_start_steps=3000", "warm_start_steps=4"), ("iterations=30000", "iterations=8"), ("eval_every=2500", "eval_every=4"),
]


def compose_block() -> str:
    text = README.read_text()
    section = text.split("## Compose it yourself", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.mark.metaworld
def test_the_compose_it_yourself_block_trains_and_evaluates(tmp_path):
    code = compose_block()
    for old, new in SMALLER:
        assert old in code, f"the README block no longer has {old!r}: update tests/test_readme.py"
        code = code.replace(old, new)
    code = code.replace('out_dir="runs/mine"', f'out_dir="{tmp_path}", progress=False, time_budget_s=600')
    scope: dict = {}
    exec(compile(code, str(README), "exec"), scope)  # noqa: S102 - the README's own code
    history = scope["history"]
    assert [h["iteration"] for h in history] == [0, 4, 8] and all(0.0 <= h["success_rate"] <= 1.0 for h in history)
    stats = scope["collector"].summary()["open the door"]
    assert stats["random_episodes"] == 2 + 2 and stats["video_episodes"] == 2
    assert (tmp_path / "history.json").is_file() and (tmp_path / "success_curve.png").is_file()
    scope["collector"].shutdown()
