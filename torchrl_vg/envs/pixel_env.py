"""The env contract every torchrl_vg component relies on, for any gymnasium env.

A gymnasium wrapper turns an env's step into: ``"pixels"`` (uint8 ``[3, H, W]``, upright), optionally
``"observation"`` (float32 state), ``info["success"]`` (bool) and ``task_name``/``task_text``
attributes; :func:`to_torchrl` makes it a TorchRL env (:class:`PixelTaskEnv`) with a ``"success"``
entry on every step. ``make_metaworld_env`` and ``make_gym_env`` are both built from these two pieces.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, OneHot, Unbounded
from torchrl.data.utils import numpy_to_torch_dtype_dict
from torchrl.envs import EnvBase

from torchrl_vg import keys

logger = logging.getLogger(__name__)

SuccessFn = Callable[[Mapping[str, Any]], Any]


def default_success(info: Mapping[str, Any]) -> Any:
    """Reads success from ``info["success"]`` (Meta-World, LIBERO) or ``info["is_success"]`` (Fetch).

    Returns ``None`` when neither key is there.

    Examples:
        >>> default_success({"success": 1.0}), default_success({"is_success": 0.0}), default_success({})
        (1.0, 0.0, None)
    """
    if "success" in info:
        return info["success"]
    return info.get("is_success")


class PixelTaskWrapper(gym.Wrapper):
    """Gives a gymnasium env the torchrl_vg observation contract.

    Args:
        env: the gymnasium env.

    Keyword Args:
        render_pixels: a callable returning the current frame as uint8 ``[3, H, W]`` (upright).
        task_name: a short identifier of the task (e.g. ``"door-open-v3"``).
        task_text: the task description given to video models (e.g. ``"open the door"``).
        state_fn: maps the env's observation to a float state vector stored under
            ``"observation"``; ``None`` leaves the state out.
        success_fn: ``info -> bool-like``, called on each step's info; defaults to
            :func:`default_success`. ``"success"`` is ``False`` after a reset.
        terminate_on_success: end the episode (``terminated``) at the first success.
        close_fn: called on ``close()`` before the env is closed (e.g. to free a renderer).
        extra_observations: more observation entries, name -> callable returning a 1-D array after
            each reset and step (dtype kept; e.g. Meta-World's ``"sim_state"`` for the oracle).

    Examples:
        >>> import gymnasium as gym, numpy as np
        >>> env = gym.make("CartPole-v1")
        >>> frame = lambda: np.zeros((3, 8, 8), np.uint8)
        >>> wrapped = PixelTaskWrapper(env, render_pixels=frame, task_name="cartpole",
        ...     task_text="balance the pole", success_fn=lambda info: False)
        >>> obs, info = wrapped.reset(seed=0)
        >>> obs["pixels"].shape, info["success"], wrapped.task_text
        ((3, 8, 8), array([False]), 'balance the pole')
    """

    def __init__(
        self,
        env: gym.Env,
        *,
        render_pixels: Callable[[], np.ndarray],
        task_name: str,
        task_text: str,
        state_fn: Callable[[Any], np.ndarray] | None = None,
        success_fn: SuccessFn | None = None,
        terminate_on_success: bool = False,
        close_fn: Callable[[], None] | None = None,
        extra_observations: Mapping[str, Callable[[], np.ndarray]] | None = None,
    ) -> None:
        super().__init__(env)
        if not isinstance(task_text, str) or not task_text.strip():
            raise ValueError(f"task_text={task_text!r} must be a non-empty string describing the task")
        self._render_pixels = render_pixels
        self._state_fn = state_fn
        self._success_fn = success_fn or default_success
        self._terminate_on_success = terminate_on_success
        self._close_fn = close_fn
        self._extra = dict(extra_observations or {})
        self.task_name = task_name
        self.task_text = task_text
        # One reset to learn the frame shape and state size (gymnasium envs may not render before it).
        obs, _ = env.reset()
        first = render_pixels()
        if not (isinstance(first, np.ndarray) and first.dtype == np.uint8 and first.ndim == 3
                and first.shape[0] == 3):
            raise ValueError(
                f"render_pixels must return uint8 [3, H, W], got "
                f"{getattr(first, 'dtype', type(first))} {getattr(first, 'shape', '')}"
            )
        spaces = {keys.PIXELS: gym.spaces.Box(0, 255, first.shape, np.uint8)}
        if state_fn is not None:
            dim = np.asarray(state_fn(obs)).reshape(-1).shape[0]
            spaces[keys.OBSERVATION] = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        for name, fn in self._extra.items():
            value = np.asarray(fn())
            spaces[name] = gym.spaces.Box(-np.inf, np.inf, value.shape, value.dtype)
        self.observation_space = gym.spaces.Dict(spaces)
        self.image_shape = first.shape

    def _observe(self, obs: Any) -> dict[str, np.ndarray]:
        out = {keys.PIXELS: self._render_pixels()}
        if self._state_fn is not None:
            out[keys.OBSERVATION] = np.asarray(self._state_fn(obs), dtype=np.float32).reshape(-1)
        for name, fn in self._extra.items():
            out[name] = np.asarray(fn())
        return out

    def _success(self, info: Mapping[str, Any]) -> bool:
        value = self._success_fn(info)
        if value is None:
            raise ValueError(
                f"env {self.task_name!r} reports no success in info (keys: {sorted(info)}); pass "
                "success_fn=lambda info: ... to compute it"
            )
        return bool(np.asarray(value).item())

    def seed_next_reset(self, seed: int) -> None:
        """Seeds the next seedless ``reset()``: its layout is then a function of ``seed`` alone.

        Collectors reset envs themselves; this is how :class:`~torchrl_vg.collectors.VideoGuidedCollector`
        gives every episode a layout that depends only on its index, so a resumed run sees the same
        layouts as an uninterrupted one.
        """
        self._pending_seed = int(seed)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is None:
            seed, self._pending_seed = getattr(self, "_pending_seed", None), None
        obs, info = self.env.reset(seed=seed, options=options)
        info = dict(info)
        info[keys.SUCCESS] = np.array([False])  # no step taken yet
        return self._observe(obs), info

    def step(self, action):
        action = np.asarray(action)
        expected = self.action_space.shape
        if expected is not None and action.shape != expected:
            raise ValueError(
                f"action of shape {tuple(action.shape)} does not fit env {self.task_name!r}: its "
                f"action space has shape {tuple(expected)}"
            )
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        success = self._success(info)
        # TorchRL's info reader takes arrays; shape [1] like "done".
        info[keys.SUCCESS] = np.array([success])
        terminated = bool(terminated) or (self._terminate_on_success and success)
        return self._observe(obs), reward, terminated, truncated, info

    def close(self):
        if self._close_fn is not None:
            self._close_fn()
            self._close_fn = None
        return super().close()


def find_pixel_wrapper(env) -> PixelTaskWrapper | None:
    """The :class:`PixelTaskWrapper` under a TorchRL env built by :func:`to_torchrl` (through any transforms), if there
    is one: how the collector seeds an episode's reset and an oracle reaches its private env's simulator.

    Examples:
        >>> from torchrl_vg.envs import make_metaworld_env
        >>> env = make_metaworld_env("handle-press", image_size=16)
        >>> type(find_pixel_wrapper(env)).__name__
        'PixelTaskWrapper'
        >>> env.close()
    """
    inner = getattr(getattr(env, "base_env", env), "_env", None)
    while inner is not None and not isinstance(inner, PixelTaskWrapper):
        inner = getattr(inner, "env", None)
    return inner


def _flag(value: bool) -> torch.Tensor:
    # a bool [1] tensor; from numpy is ~3x faster than torch.tensor([value]) and this runs 4x per step
    return torch.from_numpy(np.array([value], dtype=bool))


class PixelTaskEnv(EnvBase):
    """A :class:`PixelTaskWrapper` as a TorchRL env: its observation entries, a bool ``"success"``
    every step, ``"reward"``, ``"done"``/``"terminated"``/``"truncated"``, and an action spec from the
    gymnasium action space (``Box`` -> ``Bounded``; ``Discrete`` -> ``Categorical`` int with
    ``categorical_actions=True``, else ``OneHot``).

    Written by hand instead of TorchRL's ``GymWrapper`` because the wrapper's generic path (reading
    observations through spec encoding, an info-dict reader for ``"success"``, gym-version dispatch)
    cost a third of the 10 % that the env contract allows over the bare loop on the navigation env
    (``bench/other_envs_throughput.py``; figures in CONTRIBUTING.md's pitfalls).
    Like ``GymWrapper``, it forwards unknown attributes to the gymnasium env (``env.task_text``,
    ``env.task_name``, and, as lists, on ``SerialEnv``/``ParallelEnv`` of it), keeps that env under
    ``env._env``, and ``set_seed(seed)`` resets the env with ``seed`` (later resets continue its
    generator). Arrays that the gymnasium env returns become tensors without a copy, so its
    ``render_pixels`` and observation functions must return new arrays on every call (ours do).

    Args:
        env: the :class:`PixelTaskWrapper`.

    Keyword Args:
        device: the tensors' device; ``None`` (the default) leaves them on the CPU where they are
            made, without a per-step ``.to(device)`` copy.
        categorical_actions: discrete actions as int indices (``Categorical``) instead of one-hot.

    Examples:
        >>> import gymnasium as gym, numpy as np
        >>> from torchrl.envs.utils import check_env_specs
        >>> base = PixelTaskWrapper(gym.make("CartPole-v1"), render_pixels=lambda: np.zeros((3, 8, 8), np.uint8),
        ...     task_name="cartpole", task_text="balance the pole", success_fn=lambda info: False)
        >>> env = PixelTaskEnv(base, categorical_actions=True)
        >>> check_env_specs(env)
        >>> td = env.rollout(3)
        >>> td["pixels"].dtype, td["action"].dtype, td["next", "success"].shape, env.task_text
        (torch.uint8, torch.int64, torch.Size([3, 1]), 'balance the pole')
    """

    def __init__(
        self, env: PixelTaskWrapper, *, device: str | torch.device | None = None, categorical_actions: bool = False
    ) -> None:
        if not isinstance(env, PixelTaskWrapper):
            raise TypeError(f"PixelTaskEnv wraps a PixelTaskWrapper, got {type(env).__name__}; wrap the env in one first")
        super().__init__(device=device, batch_size=torch.Size([]))
        self._env = env
        observation = {}
        for name, space in env.observation_space.spaces.items():
            dtype = numpy_to_torch_dtype_dict[np.dtype(space.dtype)]
            if name == keys.PIXELS:
                observation[name] = Bounded(0, 255, space.shape, dtype=dtype, device=device)
            else:
                observation[name] = Unbounded(shape=space.shape, dtype=dtype, device=device)
        observation[keys.SUCCESS] = Categorical(2, shape=(1,), dtype=torch.bool, device=device)
        self.observation_spec = Composite(observation, device=device)
        space = env.action_space
        self._discrete = isinstance(space, gym.spaces.Discrete)
        self._categorical = categorical_actions
        if self._discrete:
            self._action_start = int(space.start)
            n = int(space.n)
            self.action_spec = (Categorical(n, shape=(), dtype=torch.int64, device=device) if categorical_actions
                                else OneHot(n, dtype=torch.int64, device=device))
        elif isinstance(space, gym.spaces.Box):
            self.action_spec = Bounded(
                torch.as_tensor(space.low), torch.as_tensor(space.high), space.shape,
                dtype=numpy_to_torch_dtype_dict[np.dtype(space.dtype)], device=device,
            )
        else:
            raise TypeError(
                f"action space {space} of {env.task_name!r} is not supported; use a gymnasium Box or Discrete space"
            )
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32, device=device)
        self.done_spec = Composite(
            {k: Categorical(2, shape=(1,), dtype=torch.bool, device=device) for k in (keys.DONE, keys.TERMINATED, keys.TRUNCATED)},
            device=device,
        )

    def __getattr__(self, attr: str) -> Any:
        # only reached when normal lookup fails: the gymnasium env's attributes, as with GymWrapper
        inner = self.__dict__.get("_env")
        if inner is None or attr.startswith("__"):
            raise AttributeError(f"{type(self).__name__} has no attribute {attr!r}")
        return getattr(inner, attr)

    def _tensors(self, obs: Mapping[str, np.ndarray], out: dict) -> TensorDict:
        for name, value in obs.items():
            out[name] = torch.from_numpy(value)
        td = TensorDict(out, batch_size=torch.Size([]))
        return td if self.device is None else td.to(self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        obs, _ = self._env.reset(**kwargs)
        return self._tensors(obs, {k: _flag(False) for k in (keys.SUCCESS, keys.DONE, keys.TERMINATED, keys.TRUNCATED)})

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(keys.ACTION)
        if self._discrete:
            index = action if self._categorical else action.argmax(-1)
            action = self._action_start + int(index.reshape(()).item())
        else:
            action = action.detach().cpu().numpy()
        obs, reward, terminated, truncated, info = self._env.step(action)
        terminated, truncated = bool(terminated), bool(truncated)
        return self._tensors(obs, {
            keys.SUCCESS: _flag(info[keys.SUCCESS].item()), keys.DONE: _flag(terminated or truncated),
            keys.TERMINATED: _flag(terminated), keys.TRUNCATED: _flag(truncated),
            keys.REWARD: torch.from_numpy(np.array([reward], dtype=np.float32)),
        })

    def _set_seed(self, seed: int | None) -> None:
        self._env.reset(seed=seed)

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.is_closed = True
        self._env.close()


def to_torchrl(
    env: PixelTaskWrapper, *, device: str | torch.device | None = None, seed: int | None = None, categorical_actions: bool = False
) -> PixelTaskEnv:
    """The TorchRL env of a :class:`PixelTaskWrapper` (a :class:`PixelTaskEnv`), seeded with
    ``env.set_seed(seed)`` when ``seed`` is given. Discrete action spaces become ``Categorical`` int
    actions with ``categorical_actions=True``, else one-hot. ``device=None`` (the default) leaves
    the tensors on the CPU where they are made: an explicit ``"cpu"`` moves every step's tensordict
    to it, a copy that is a large share of TorchRL's per-step overhead on a fast env
    (``bench/other_envs_throughput.py``).

    Examples:
        >>> import gymnasium as gym, numpy as np
        >>> from torchrl.envs.utils import check_env_specs
        >>> base = PixelTaskWrapper(gym.make("CartPole-v1"), render_pixels=lambda: np.zeros((3, 8, 8), np.uint8),
        ...     task_name="cartpole", task_text="balance the pole", success_fn=lambda info: False)
        >>> env = to_torchrl(base, seed=0)
        >>> check_env_specs(env)
        >>> td = env.rollout(3)
        >>> td["pixels"].dtype, td["next", "success"].shape
        (torch.uint8, torch.Size([3, 1]))
    """
    torchrl_env = PixelTaskEnv(env, device=device, categorical_actions=categorical_actions)
    if seed is not None:
        torchrl_env.set_seed(seed)
    return torchrl_env
