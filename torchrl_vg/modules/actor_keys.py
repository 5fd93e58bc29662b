"""The tensordict keys an actor reads and writes, checked once for every actor of the package."""

from __future__ import annotations

from collections.abc import Sequence

from tensordict.utils import NestedKey

from torchrl_vg import keys


def actor_keys(
    in_keys: Sequence[NestedKey] | None,
    out_keys: Sequence[NestedKey] | None,
    goal_conditioned: bool,
    default_out: Sequence[NestedKey],
) -> tuple[list[NestedKey], list[NestedKey]]:
    """``(in_keys, out_keys)`` of an image actor: the observation (and goal) images in, its outputs out.

    ``None`` gives the defaults (``["pixels", "goal_pixels"]``, or ``["pixels"]`` without a goal, and
    ``default_out``); given keys must be as many as the defaults.

    Examples:
        >>> actor_keys(None, None, True, ["action"])
        (['pixels', 'goal_pixels'], ['action'])
        >>> actor_keys(["rgb", ("plan", "goal")], ["act"], True, ["action"])
        (['rgb', ('plan', 'goal')], ['act'])
        >>> actor_keys(["rgb"], None, True, ["action"])
        Traceback (most recent call last):
        ...
        ValueError: in_keys=['rgb'] must name 2 keys (observation image, goal image); the defaults are ['pixels', 'goal_pixels']
    """
    defaults_in = [keys.PIXELS, keys.GOAL_PIXELS] if goal_conditioned else [keys.PIXELS]
    what_in = "observation image, goal image" if goal_conditioned else "observation image"
    checked = []
    for name, given, default, what in (("in_keys", in_keys, defaults_in, what_in), ("out_keys", out_keys, list(default_out), ", ".join(map(str, default_out)))):
        value = list(default) if given is None else list(given)
        if len(value) != len(default):
            raise ValueError(f"{name}={value!r} must name {len(default)} keys ({what}); the defaults are {default}")
        checked.append(value)
    return checked[0], checked[1]
