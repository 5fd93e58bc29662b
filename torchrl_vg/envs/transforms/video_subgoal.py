"""The video model's imagined frames as the policy's goals, one after the other.

On reset, the video model plans from the first frame and the task text; the current plan frame is
written as ``"goal_pixels"`` on every step. After ``steps_per_subgoal`` env steps the goal moves to
the next frame (a range draws a budget per frame, as the paper's release does: 4-6 policy calls of 8
actions); when the plan is used up and ``replan`` is set, the model plans again from the latest
frame (long-horizon replanning), otherwise the goal stays on the last frame. With
``replan_each_subgoal`` (off by default, the paper's open loop), the goal's move to the next frame
plans the rest of the plan again from the current observation (SuSIE's closed loop: each subgoal is
imagined from where the robot is, not from the previous imagined frame).

Only the current goal frame goes into each step's tensordict. The plans themselves (``[T, 3, H, W]``
per env) stay in the transform (:attr:`VideoSubgoalTransform.plans`): written into every step, a
7-frame plan would make each stored step 8x the size of its observation. The small per-env counters
(frame index, steps on the frame, its budget) are observations declared in the specs, so batched
envs keep one schedule each and reset independently.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from torchrl_vg import keys
from torchrl_vg.video.video_model import VideoModel


def _model_replans_each_subgoal(video_model) -> bool:
    """The ``replan_each_subgoal`` attribute of ``video_model`` or of a model it wraps (``.model``), else ``False``."""
    for _ in range(8):  # a wrapper of a wrapper of ...: a few levels at most
        if hasattr(video_model, "replan_each_subgoal"):
            return bool(video_model.replan_each_subgoal)
        video_model = getattr(video_model, "model", None)
    return False


class VideoSubgoalTransform(Transform):
    """Writes the video model's current subgoal frame as ``"goal_pixels"``.

    Args:
        video_model: any :class:`~torchrl_vg.video.VideoModel`.

    Keyword Args:
        steps_per_subgoal: env steps per plan frame: an int, or a ``(low, high)`` range drawn
            uniformly (inclusive) for each frame.
        replan: plan again from the latest frame when the plan is used up.
        replan_each_subgoal: when a frame's step budget ends, plan the remaining frames again from
            the current observation (``T - i`` frames when the goal moves to frame ``i``; the first
            becomes the goal). ``None`` (default): the video model's own ``replan_each_subgoal``
            attribute (looked up through wrappers' ``.model``; e.g.
            :class:`~torchrl_vg.video.SubgoalImageModel` built with ``closed_loop=True``), else
            ``False``: the plan of a reset is followed to its end, as in the paper.
        num_frames: frames per plan (default: the model's).
        tasks: task texts, one per env of the batch (default: the env's ``task_text``).
        seed: seeds the per-frame budgets and the video model's sampling.
        in_keys: the observation the video model plans from (default ``["pixels"]``).
        out_keys: where the current goal frame is written (default ``["goal_pixels"]``).
        reset_key: the env's partial-reset key (default: the parent env's only reset key, as
            TorchRL's own stateful transforms find it).

    Examples:
        >>> import torch
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_vg.envs import make_metaworld_env
        >>> from torchrl_vg.video import OracleVideoModel
        >>> env = TransformedEnv(make_metaworld_env("handle-press", image_size=32, seed=0, sim_state=True),
        ...     VideoSubgoalTransform(OracleVideoModel(image_size=32), steps_per_subgoal=4))
        >>> td = env.rollout(6)
        >>> td["goal_pixels"].shape, td["subgoal_index"].flatten().tolist()
        (torch.Size([6, 3, 32, 32]), [0, 0, 0, 0, 1, 1])
        >>> env.transform.plans.shape  # the current plan, kept in the transform
        torch.Size([7, 3, 32, 32])
        >>> torch.equal(td["goal_pixels"][-1], env.transform.plans[1])
        True
        >>> env.close()
    """

    def __init__(
        self,
        video_model: VideoModel,
        *,
        steps_per_subgoal: int | Sequence[int] = (32, 48),
        replan: bool = True,
        replan_each_subgoal: bool | None = None,
        num_frames: int | None = None,
        tasks: Sequence[str] | None = None,
        seed: int | None = None,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        reset_key: NestedKey | None = None,
    ) -> None:
        in_keys = [keys.PIXELS] if in_keys is None else list(in_keys)
        out_keys = [keys.GOAL_PIXELS] if out_keys is None else list(out_keys)
        if len(in_keys) != 1 or len(out_keys) != 1:
            raise ValueError(f"in_keys={in_keys!r} and out_keys={out_keys!r} must name one key each: the frame planned from and the goal written")
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        if not callable(getattr(video_model, "generate", None)):
            raise TypeError(f"video_model must implement generate(pixels, tasks, ...), got {type(video_model).__name__}")
        pair = (steps_per_subgoal, steps_per_subgoal) if isinstance(steps_per_subgoal, int) else tuple(steps_per_subgoal)
        low, high = pair if len(pair) == 2 else (0, 0)  # any other length fails the check below, naming the value
        if not (isinstance(low, int) and isinstance(high, int) and 1 <= low <= high):
            raise ValueError(f"steps_per_subgoal={steps_per_subgoal!r} must be a positive int or a (low, high) range with low <= high")
        self.video_model, self.replan = video_model, replan
        self.replan_each_subgoal = _model_replans_each_subgoal(video_model) if replan_each_subgoal is None else bool(replan_each_subgoal)
        self.budget_range = (low, high)
        self.num_frames = num_frames or video_model.num_frames
        self._tasks = list(tasks) if tasks is not None else None
        self.reset_key = reset_key
        self.generator = torch.Generator()
        if seed is None:
            self.generator.seed()
        else:
            self.generator.manual_seed(seed)
        self._env_generators: dict[int, torch.Generator] = {}  # rows seeded by seed_envs, else self.generator
        #: how many plans were generated (resets and replans)
        self.n_plans = 0
        #: how many of the next reset calls plan (``None``: every one; a call plans all the rows it resets). A reset
        #: call past them writes each reset row's own frame as a placeholder plan and its env's replans are skipped
        #: until a planned reset: for a collector whose own reset after an episode's last step (or after an early
        #: ``done``) starts steps it throws away, so that the video model is not sampled for them
        #: (:class:`~torchrl_vg.collectors.VideoGuidedCollector` sets 1 before each episode). Written by hand:
        #: TorchRL's collector always resets a done env (``reset_when_done`` is deprecated) and a transform cannot
        #: tell that reset from the next episode's.
        self.planned_resets: int | None = None
        self._unplanned: torch.Tensor | None = None  # [n_envs] bool: rows reset past planned_resets
        self._plans: torch.Tensor | None = None  # [n_envs, T, 3, H, W] uint8, one row per env of the batch
        self._batch: torch.Size = torch.Size()

    @property
    def reset_key(self) -> NestedKey:
        """The partial-reset key read on reset (the parent env's, unless given)."""
        if self._reset_key is None:
            reset_keys = self.parent.reset_keys if self.parent is not None else ["_reset"]
            if len(reset_keys) != 1:
                raise RuntimeError(f"the env has reset keys {reset_keys}: pass reset_key= to VideoSubgoalTransform")
            self._reset_key = reset_keys[0]
        return self._reset_key

    @reset_key.setter
    def reset_key(self, value: NestedKey | None) -> None:
        self._reset_key = value

    @property
    def plans(self) -> torch.Tensor:
        """The current plan of every env, uint8 ``[*batch, T, 3, H, W]`` (after the first reset)."""
        if self._plans is None:
            raise RuntimeError("no plan yet: reset the env first")
        return self._plans.reshape(*self._batch, *self._plans.shape[1:])

    # -- specs --------------------------------------------------------------------------------
    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        pixels = observation_spec[self.in_keys[0]]
        batch = pixels.shape[:-3]
        observation_spec[self.out_keys[0]] = pixels.clone()
        for key in (keys.SUBGOAL_INDEX, keys.SUBGOAL_STEPS, keys.SUBGOAL_BUDGET):
            observation_spec[key] = Unbounded(shape=(*batch, 1), dtype=torch.int64, device=pixels.device)
        return observation_spec

    # -- helpers ------------------------------------------------------------------------------
    def _task_list(self, n: int) -> list[str]:
        if self._tasks is None:
            value = getattr(self.parent, "task_text", None)
            if value is None:
                raise ValueError("the env has no task_text: pass tasks=[...] to VideoSubgoalTransform")
            self._tasks = [value] if isinstance(value, str) else list(value)
        if len(self._tasks) == 1 and n > 1:
            self._tasks = self._tasks * n
        if len(self._tasks) != n:
            raise ValueError(f"{len(self._tasks)} task texts for {n} envs; pass one per env")
        return self._tasks

    def seed_envs(self, seeds: Mapping[int, int]) -> None:
        """Gives env rows their own generator (their budgets and plans' sampling), e.g. one per episode.

        ``seeds`` maps a row of the (flattened) batch to a seed; other rows keep drawing from
        :attr:`generator`. A row's budgets then depend on its seed alone, whatever the other envs do;
        so does its plan when it plans alone (a batched plan of several such rows is sampled with one
        generator seeded from theirs: the :class:`~torchrl_vg.video.VideoModel` interface takes one).
        Call it before the reset that starts the rows' episodes.
        """
        for row, seed in seeds.items():
            self._env_generators[int(row)] = torch.Generator().manual_seed(int(seed))

    def _generators(self, which: torch.Tensor) -> list[torch.Generator]:
        return [self._env_generators.get(row, self.generator) for row in which.nonzero().flatten().tolist()]

    def _budgets(self, which: torch.Tensor) -> torch.Tensor:
        low, high = self.budget_range
        if not self._env_generators:
            return torch.randint(low, high + 1, (int(which.sum()), 1), generator=self.generator)
        return torch.cat([torch.randint(low, high + 1, (1, 1), generator=g) for g in self._generators(which)])

    def _plan_generator(self, which: torch.Tensor) -> torch.Generator:
        generators = self._generators(which) if self._env_generators else [self.generator]
        if len(generators) == 1:
            return generators[0]
        return torch.Generator().manual_seed(sum(int(torch.randint(2**62, (1,), generator=g)) for g in generators) % 2**63)

    def _plan(self, source: TensorDictBase, which: torch.Tensor, tasks: list[str], num_frames: int | None = None) -> torch.Tensor:
        pixels = source.get(self.in_keys[0])
        num_frames = num_frames or self.num_frames
        extra = {}
        for k in getattr(self.video_model, "condition_keys", ()):
            if source.get(k, None) is None:
                raise KeyError(f"{type(self.video_model).__name__} plans from the env's {k!r}, which the env does not give: make the "
                               f"env with it (make_metaworld_env(..., {k}=True) for the oracle)")
            extra[k] = source.get(k)[which]
        plan = self.video_model.generate(
            pixels[which], [t for t, w in zip(tasks, which.tolist()) if w], num_frames=num_frames,
            generator=self._plan_generator(which), **extra,
        )
        expected = (int(which.sum()), num_frames, *pixels.shape[-3:])
        if plan.dtype != torch.uint8 or tuple(plan.shape) != expected:
            raise ValueError(f"the video model returned {plan.dtype} {tuple(plan.shape)}; expected uint8 {expected}")
        self.n_plans += int(which.sum())
        return plan.to(pixels.device)

    @staticmethod
    def _flat(td: TensorDictBase) -> TensorDictBase:
        return td.reshape(-1) if td.ndim else td.unsqueeze(0)

    def _write(self, out: TensorDictBase, index: torch.Tensor, steps: torch.Tensor, budget: torch.Tensor) -> None:
        goal = self._plans[torch.arange(self._plans.shape[0]), index.squeeze(-1).to(self._plans.device)]
        batch = out.batch_size
        for key, value in ((keys.SUBGOAL_INDEX, index), (keys.SUBGOAL_STEPS, steps), (keys.SUBGOAL_BUDGET, budget)):
            out.set(key, value.reshape(*batch, 1))
        out.set(self.out_keys[0], goal.reshape(*batch, *goal.shape[1:]))

    # -- hooks --------------------------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None, tensordict_reset: TensorDictBase) -> TensorDictBase:
        flat_new = self._flat(tensordict_reset)
        n = flat_new.shape[0]
        reset = tensordict.get(self.reset_key, None) if tensordict is not None else None
        which = torch.ones(n, dtype=torch.bool) if reset is None else reset.reshape(n, -1).any(-1).cpu()
        pixels = flat_new.get(self.in_keys[0])
        if self._plans is None or self._plans.shape[0] != n or self._plans.shape[2:] != pixels.shape[1:]:
            self._plans = torch.zeros(n, self.num_frames, *pixels.shape[1:], dtype=torch.uint8, device=pixels.device)
            self._unplanned = torch.zeros(n, dtype=torch.bool)
        self._batch = tensordict_reset.batch_size
        # On a partial reset TorchRL keeps the other envs' entries from before and only takes the reset
        # envs' rows of what this returns; the other rows' counters are placeholders.
        index = torch.zeros(n, 1, dtype=torch.int64)
        steps = torch.zeros(n, 1, dtype=torch.int64)
        budget = torch.ones(n, 1, dtype=torch.int64)
        if which.any():
            if self.planned_resets is not None and self.planned_resets <= 0:  # steps nobody keeps: no plan for them
                self._plans[which] = pixels[which].unsqueeze(1)
                self._unplanned |= which
            else:
                self._plans[which] = self._plan(flat_new, which, self._task_list(n))
                self._unplanned &= ~which
                if self.planned_resets is not None:
                    self.planned_resets -= 1
            budget[which] = self._budgets(which)
        self._write(tensordict_reset, index, steps, budget)
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        flat_now, flat_next = self._flat(tensordict), self._flat(next_tensordict)
        n = flat_now.shape[0]
        if self._plans is None or self._plans.shape[0] != n:
            raise RuntimeError(f"VideoSubgoalTransform has plans for {0 if self._plans is None else self._plans.shape[0]} envs, "
                               f"the step has {n}: reset the env before stepping it")
        index = flat_now.get(keys.SUBGOAL_INDEX).clone()
        budget = flat_now.get(keys.SUBGOAL_BUDGET).clone()
        # TorchRL's partial steps ("_step", e.g. finished envs of a batch left still): only the stepped envs' counters move
        stepped = flat_now.get("_step", None)
        stepped = torch.ones(n, dtype=torch.bool) if stepped is None else stepped.reshape(n, -1).any(-1).cpu()
        steps = flat_now.get(keys.SUBGOAL_STEPS) + stepped.reshape(n, 1).to(index.device)
        advance = (steps >= budget).reshape(n) & stepped
        planned = ~self._unplanned.to(index.device)
        if advance.any():
            index[advance] += 1
            steps[advance] = 0
            budget[advance] = self._budgets(advance)
            if self.replan_each_subgoal:  # (no row to replan: no call)
                self._replan_rest(flat_next, advance & planned & (index < self.num_frames).reshape(n), index, self._task_list(n))
        exhausted = (index >= self.num_frames).reshape(n) & stepped
        if exhausted.any():
            if self.replan:
                replanned = exhausted & planned
                if replanned.any():
                    self._plans[replanned] = self._plan(flat_next, replanned, self._task_list(n))
                index[exhausted] = 0
            else:
                index = index.clamp(max=self.num_frames - 1)
        self._write(next_tensordict, index, steps, budget)
        return next_tensordict

    def _replan_rest(self, source: TensorDictBase, which: torch.Tensor, index: torch.Tensor, tasks: list[str]) -> None:
        """Plans frames ``index..T-1`` of the ``which`` rows again from their current observation (one call per
        count of frames left: rows of a batch may stand at different frames)."""
        left = (self.num_frames - index).reshape(-1).to(which.device)
        for count in sorted(set(left[which].tolist())):
            rows = which & (left == count)
            self._plans[rows, self.num_frames - count:] = self._plan(source, rows, tasks, num_frames=count)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError("VideoSubgoalTransform only works inside an env (TransformedEnv), not on stored data")
