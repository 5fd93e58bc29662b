"""Parallel env workers: how many (``num_workers``, ``"auto"`` = the machine's cores), and the batched env they run.

One worker is the env in this process (a TorchRL ``SerialEnv`` of one, so one code path serves every count);
more are TorchRL ``ParallelEnv`` worker processes, each stepping its own copy of the task's env. Episodes
that run on workers get their layout from a seed passed to their own reset (``list_of_kwargs``), so an
episode's layout does not depend on which worker runs it or how many there are.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import torch
from torchrl.envs import EnvBase, ParallelEnv, SerialEnv


def available_cores() -> int:
    """The cores this process may use (its CPU affinity where the OS has one, else ``os.cpu_count()``), at least 1.

    Examples:
        >>> available_cores() >= 1
        True
    """
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # macOS, Windows: no affinity call
        return max(1, os.cpu_count() or torch.get_num_threads())


def resolve_num_workers(value: int | str, n_jobs: int, *, name: str = "num_workers") -> int:
    """The worker count of a ``num_workers`` value: an int >= 1 or ``"auto"`` (the cores this process may use),
    capped by ``n_jobs`` (the episodes to run: more workers would sit idle).

    Raises:
        ValueError: ``value`` is neither ``"auto"`` nor an int >= 1 (the message names ``name`` and the value).

    Examples:
        >>> resolve_num_workers(4, 25), resolve_num_workers(4, 2), resolve_num_workers("auto", 1)
        (4, 2, 1)
        >>> resolve_num_workers(0, 25)
        Traceback (most recent call last):
        ...
        ValueError: num_workers=0 must be an int >= 1 or 'auto' (the cores this process may use)
    """
    if value == "auto":
        value = available_cores()
    elif isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name}={value!r} must be an int >= 1 or 'auto' (the cores this process may use)")
    return max(1, min(value, n_jobs))


def make_batched_env(make_env: Callable[[], EnvBase], num_workers: int) -> EnvBase:
    """``num_workers`` copies of ``make_env()``'s env as one TorchRL env of batch ``[num_workers]``: in this
    process for one worker (``SerialEnv``), in worker processes otherwise (``ParallelEnv``, ``spawn``:
    ``make_env`` must pickle, e.g. a ``functools.partial`` of an env factory, not a lambda).

    Examples:
        >>> import functools
        >>> from torchrl_vg.envs import make_metaworld_env
        >>> env = make_batched_env(functools.partial(make_metaworld_env, "handle-press", image_size=16), 1)
        >>> td = env.reset(list_of_kwargs=[{"seed": 3}])  # each worker's reset seeds its layout
        >>> type(env).__name__, td["pixels"].shape
        ('SerialEnv', torch.Size([1, 3, 16, 16]))
        >>> env.close()
    """
    if isinstance(num_workers, bool) or not isinstance(num_workers, int) or num_workers < 1:
        raise ValueError(f"num_workers={num_workers!r} must be an int >= 1")
    if num_workers == 1:
        return SerialEnv(1, make_env)
    return ParallelEnv(num_workers, make_env)
