"""The paper's baselines with action labels: BC, GCBC, DP BC, DP GCBC and multi-task BC, trained on expert demos.

Each baseline is one of our policies plus a data source: the same networks, losses and trainer as
the method, but the replay holds expert demonstrations (with their actions) instead of exploration,
and nothing is collected while training.

=========  ==============================================  ==========================
baseline   network                                          conditioning
=========  ==============================================  ==========================
bc         :class:`GoalConditionedMLPActor` (ResNet18+MLP)  observation (next action)
gcbc       :class:`GoalConditionedMLPActor`                 observation + goal (stacked)
dp_bc      :class:`ChunkedDiffusionActor`                   observation (action chunk)
dp_gcbc    :class:`ChunkedDiffusionActor` (= ours)          observation + goal
mt_bc      :class:`GoalConditionedMLPActor`                 observation + the task text's feature
=========  ==============================================  ==========================

``mt_bc`` is the paper's multi-task BC (its appendix, for the multi-task benchmarks): one policy for several tasks,
the image features concatenated with the task description's text feature (MiniLM here, offline; CLIP in the paper),
trained on every task's demos and evaluated on each (:meth:`Baseline.policy_for`).

Goals in training are the demo frame ``horizon`` steps later (hindsight, as for our method); at
evaluation they are the video model's frames, exactly as our policy gets them.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.data import TensorSpec
from torchrl.objectives.common import LossModule

from torchrl_vg import keys
from torchrl_vg.data.demos import ExpertEpisode
from torchrl_vg.data.hindsight_replay_buffer import HindsightReplayBuffer
from torchrl_vg.experiment.policy import make_policy
from torchrl_vg.modules.ema import PolicyEMA
from torchrl_vg.trainers.video_guided_trainer import VideoGuidedTrainer, checkpoint_folder

logger = logging.getLogger(__name__)

#: the baselines, in the paper's table order
BASELINES = ("bc", "gcbc", "dp_bc", "dp_gcbc", "mt_bc")
#: the baselines trained once on several tasks' demos (the others: one per task)
MULTI_TASK_BASELINES = ("mt_bc",)


class WithTaskId(TensorDictModuleBase):
    """``policy`` acting on one task of a multi-task baseline: writes that task's ``"task_id"`` into every call's input.

    Examples:
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> echo = TensorDictModule(lambda i: i * 1, in_keys=["task_id"], out_keys=["action"])
        >>> WithTaskId(echo, 2)(TensorDict({}, []))["action"].tolist()
        2
    """

    def __init__(self, policy: TensorDictModuleBase, task_id: int) -> None:
        super().__init__()
        self.policy = policy
        # a buffer, so that a weight sync (EvaluationWorkers.sync: the state dict) also carries which task it plays
        self.register_buffer("task_index", torch.tensor(int(task_id)))
        self.in_keys = [k for k in policy.in_keys if k != keys.TASK_ID]
        self.out_keys = list(policy.out_keys)

    @property
    def task_id(self) -> int:
        """The task id written into every call's input."""
        return int(self.task_index)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(keys.TASK_ID, torch.full(tensordict.batch_size, self.task_id, dtype=torch.int64))
        return self.policy(tensordict)


@dataclass
class Baseline:
    """A baseline's pieces: the network trained, its loss, its EMA and the policy acting in envs.

    Examples:
        >>> from torchrl.data import Bounded
        >>> b = make_baseline("dp_bc", Bounded(-1.0, 1.0, shape=(4,)), image_size=32)
        >>> b.name, type(b.loss).__name__, type(b.env_policy).__name__
        ('dp_bc', 'ChunkedDiffusionLoss', 'ChunkExecutor')
    """

    name: str
    actor: nn.Module
    loss: LossModule
    ema: PolicyEMA
    env_policy: TensorDictModuleBase
    task_texts: tuple[str, ...] = ()  # a multi-task baseline's tasks, in the order of its task ids
    horizon: int = 16  # the hindsight goal's distance and the demo ends' padding (the diffusion actor's chunk has its own)

    def policy_for(self, task_text: str) -> TensorDictModuleBase:
        """The policy acting on ``task_text``: :attr:`env_policy`, told the task's id when the baseline is multi-task.

        Examples:
            >>> from torchrl.data import Bounded
            >>> b = make_baseline("mt_bc", Bounded(-1.0, 1.0, shape=(4,)), image_size=32, task_texts=["open the door", "close the door"])
            >>> b.policy_for("close the door").task_id, b.policy_for("open the door").in_keys
            (1, ['pixels'])
        """
        if not self.task_texts:
            return self.env_policy
        if task_text not in self.task_texts:
            raise ValueError(f"{self.name} was trained on {list(self.task_texts)}, not on {task_text!r}: train it with that task's demos too")
        return WithTaskId(self.env_policy, self.task_texts.index(task_text))


def make_baseline(
    name: str,
    action_spec: TensorSpec,
    *,
    image_size: int | Sequence[int],
    preset: str = "small",
    horizon: int = 16,
    n_action_steps: int = 8,
    timestep_spacing: str = "trailing",
    task_texts: Sequence[str] | None = None,
    text_encoder=None,
) -> Baseline:
    """Builds one baseline's network, loss, EMA and env policy with :func:`~torchrl_vg.experiment.make_policy`, the
    factory of our policy: the same networks, without goals for ``bc`` and ``dp_bc``.

    Args:
        name: one of :data:`BASELINES`.
        action_spec: the env's action spec.

    Keyword Args:
        image_size: the env's image size.
        preset: ``"paper"`` (ResNet18 encoders, the paper's sizes) or ``"small"`` (CPU).
        horizon, n_action_steps: the diffusion baselines' chunk (16 predicted, 8 executed); ``horizon`` is also the
            single-action baselines' hindsight goal distance (GCBC's goal: the demo frame ``horizon`` steps on).
        timestep_spacing: the diffusion baselines' DDIM spacing, as ours (``policy.timestep_spacing``).
        task_texts: ``mt_bc``: the tasks it learns (their ids in this order).
        text_encoder: ``mt_bc``: ``texts -> [n, L, dim]`` (default :class:`~torchrl_vg.video.MiniLMTextEncoder`, offline);
            a task's feature is the mean over its tokens.

    Examples:
        >>> from torchrl.data import Bounded
        >>> b = make_baseline("gcbc", Bounded(-1.0, 1.0, shape=(4,)), image_size=32)
        >>> type(b.actor).__name__, b.actor.goal_conditioned
        ('GoalConditionedMLPActor', True)
    """
    if name not in BASELINES:
        raise ValueError(f"baseline {name!r} is unknown; use one of {BASELINES}")
    features, texts = None, ()
    if name in MULTI_TASK_BASELINES:
        texts = tuple(task_texts or ())
        if not texts or len(set(texts)) != len(texts):
            raise ValueError(f"{name} is conditioned on its tasks' texts: give task_texts=[...] (distinct texts, one per task), got {task_texts!r}")
        if text_encoder is None:
            from torchrl_vg.video.text import MiniLMTextEncoder  # loads a sentence model: only for the multi-task baseline

            text_encoder = MiniLMTextEncoder()
        features = text_encoder(list(texts)).mean(dim=1)  # [n, dim]: one feature per task text
    elif task_texts is not None:
        raise ValueError(f"task_texts is for the multi-task baselines {MULTI_TASK_BASELINES}, not {name!r}")
    policy = make_policy(action_spec, kind="diffusion" if name.startswith("dp_") else "mlp", image_size=image_size, preset=preset,
                         horizon=horizon, n_action_steps=n_action_steps, timestep_spacing=timestep_spacing,
                         goal_conditioned=name.endswith("gcbc"), task_features=features)
    return Baseline(name, policy.actor, policy.loss, policy.ema, policy.env_policy, texts, horizon)


def demo_replay_buffer(
    demos: Sequence[ExpertEpisode], *, horizon: int = 16, batch_size: int = 64, seed: int | None = 0, pad_end: bool = True,
    tasks: Sequence[str] = (),
) -> HindsightReplayBuffer:
    """A replay buffer holding the demos (with actions): the baselines' only data. ``pad_end``: each demo's end is
    padded with ``horizon - 1`` steps at its last frame and action (:meth:`ExpertEpisode.as_steps`), as Diffusion
    Policy does, so that chunks also start in a demo's last ``horizon - 1`` steps (the approach to success). ``tasks``: the
    task texts' ids in this order (a multi-task baseline's :attr:`Baseline.task_texts`); a demo of another task is an error.

    Examples:
        >>> import torch
        >>> ep = ExpertEpisode(torch.zeros(21, 3, 8, 8, dtype=torch.uint8), "t", "task", torch.zeros(20, 4))
        >>> demo_replay_buffer([ep, ep], horizon=4, batch_size=5).sample()["action_chunk"].shape
        torch.Size([5, 4, 4])
    """
    if not demos:
        raise ValueError("no demos: record them with record_expert_episodes(..., keep_actions=True)")
    pad = horizon - 1 if pad_end else 0
    longest = max(ep.actions.shape[0] if ep.actions is not None else 0 for ep in demos) + pad
    buffer = HindsightReplayBuffer(len(demos), horizon=horizon, batch_size=batch_size, max_episode_steps=max(longest, horizon), seed=seed)
    if tasks:
        unknown = sorted({ep.task_text for ep in demos} - set(tasks))
        if unknown:
            raise ValueError(f"demos of {unknown} are not among the tasks {list(tasks)} the policy's task ids name")
        buffer.tasks = list(tasks)  # sampled task ids index these texts, as the actor's task_features rows
    for ep in demos:
        buffer.extend(ep.as_steps(pad_end=pad), task=ep.task_text)
    return buffer


def train_baseline(
    baseline: Baseline,
    demos: Sequence[ExpertEpisode],
    *,
    steps: int,
    batch_size: int = 64,
    lr: float = 1e-4,
    time_budget_s: float | None = None,
    out_dir: str | Path,
    progress: bool = True,
    seed: int | None = 0,
    evaluate_fn=None,
    eval_every: int = 0,
    flat_window: int = 0,
    flat_points: float = 8.0,
    flat_rise: float | None = None,
    flat_floor: float | None = 0.0,
    min_steps: int = 0,
    ckpt_every: int = 0,
    resume: bool = False,
) -> VideoGuidedTrainer:
    """Trains a baseline on the demos with the method's trainer (AdamW, clipping, EMA), offline.

    With ``evaluate_fn(policy, iteration) -> {"success_rate", ...}`` and ``eval_every``, the EMA policy is evaluated
    every ``eval_every`` updates (``trainer.history``: its curve); with ``flat_window``, training stops once its curve
    has flattened: the last ``flat_window`` evaluations within ``flat_points`` points of each other (and, with
    ``flat_floor``, averaging at least that many percent: a curve that has not left 0 is not flat; with ``flat_rise``,
    the evaluations of the last third of the updates at most that many points above the middle third's: no slow
    climb), after at least ``min_steps`` updates (:func:`curve_flattened`). ``steps`` and ``time_budget_s`` still end it first.

    A stopped baseline goes on where it stopped: SIGINT / SIGTERM end training with a checkpoint in ``out_dir`` (as
    every ``ckpt_every`` updates), and ``resume=True`` loads the checkpoint there, when there is one (weights, EMA,
    optimiser, RNG states, the curve so far and the wall time spent of the budget), then trains the updates left (none
    when its curve had already flattened).

    Returns:
        the trainer (``trainer.step`` updates done; ``baseline.env_policy`` acts with the EMA).

    Examples:
        >>> import tempfile, torch
        >>> from torchrl.data import Bounded
        >>> ep = ExpertEpisode(torch.randint(0, 255, (21, 3, 16, 16), dtype=torch.uint8), "t", "task", torch.rand(20, 4) * 2 - 1)
        >>> b = make_baseline("dp_bc", Bounded(-1.0, 1.0, shape=(4,)), image_size=16, horizon=4, n_action_steps=2)
        >>> with tempfile.TemporaryDirectory() as d:
        ...     first = train_baseline(b, [ep], steps=3, batch_size=4, out_dir=d, progress=False, ckpt_every=3)
        ...     again = train_baseline(b, [ep], steps=5, batch_size=4, out_dir=d, progress=False, resume=True)  # 2 more
        >>> first.step, again.step
        (3, 5)
    """
    horizon = getattr(baseline.actor, "horizon", baseline.horizon)  # the single-action actors have none: the baseline's
    buffer = demo_replay_buffer(demos, horizon=horizon, batch_size=batch_size, seed=seed, tasks=baseline.task_texts)
    trainer = VideoGuidedTrainer(
        baseline.loss, None, buffer, baseline.ema, env_policy=baseline.env_policy, warm_start_steps=0, iterations=steps, lr=lr,
        out_dir=out_dir, time_budget_s=time_budget_s, progress=progress, evaluate_fn=evaluate_fn, eval_every=eval_every, ckpt_every=ckpt_every,
    )
    if resume and checkpoint_folder(out_dir) is not None:
        trainer.load_checkpoint()  # the demos' buffer, as saved (the same demos, so the same steps), and the training state
        logger.info("%s: resumed at update %d (%.0f s of its budget spent)", baseline.name, trainer.step, trainer.wall_time)

    def flattened() -> bool:
        if not (flat_window and trainer.step >= min_steps and curve_flattened(trainer.history, flat_window, flat_points, flat_rise, flat_floor)):
            return False
        rates = [round(100 * h["success_rate"]) for h in trainer.history[-flat_window:]]
        logger.info("the curve has flattened at update %d (the last %d evaluations: %s %%): stopping", trainer.step, flat_window, rates)
        return True

    if not flattened():  # a baseline stopped in the evaluation that flattened its curve is done: no update more
        for _ in trainer.steps():
            trainer.finish_step(trainer.update())
            if flattened():
                trainer.end_early()  # the trainer's steps end here, unless a stop was asked in this step: it raises then
    baseline.ema.module  # noqa: B018 - copy the final average into the acting policy
    return trainer


def curve_flattened(history: Sequence[dict], window: int, points: float = 8.0, rise: float | None = None, floor: float | None = 0.0) -> bool:
    """Whether the curve in ``history`` (dicts with ``"success_rate"`` and ``"step"``) has flattened: its last ``window``
    evaluations lie within ``points`` percentage points of each other and average at least ``floor`` percent and, with
    ``rise``, the evaluations of the last third of its updates average at most ``rise`` points above those of the
    middle third (``False`` with fewer evaluations than that needs).

    Why the third test: at 25 episodes an evaluation is +-10 points, so two of a curve that climbs slowly (0, 4, 8, 12 %:
    a diffusion policy early on) lie within 8 points of each other and the first test alone calls it flat. Comparing
    thirds of the updates done (not a fixed number of evaluations) sees a climb of any speed once the run is long enough:
    it stops when training as long again gave little. A falling or level curve passes. Why the floor: a curve still
    near 0 (DP BC at 0 / 4 / 8 / 4 % after 4,000 updates) is level only because it has not started; below the floor a
    method trains its whole budget, so that "it fails" is said of the budget, not of the stopping rule.

    Examples:
        >>> def curve(*rates):
        ...     return [{"step": 1000 * (i + 1), "success_rate": r / 100} for i, r in enumerate(rates)]
        >>> c = curve(0, 32, 60, 64, 56)
        >>> curve_flattened(c, 2), curve_flattened(c, 3), curve_flattened(c, 4), curve_flattened(c[:1], 2)
        (True, True, False, False)
        >>> curve_flattened(curve(0, 4, 8, 12), 2), curve_flattened(curve(0, 4, 8, 12), 2, rise=4)  # a slow climb
        (True, False)
        >>> curve_flattened(curve(0, 4, 8, 12, 20, 24, 20), 2, rise=4)  # 5k-7k: 21 %, 3k-4k: 10 %
        False
        >>> curve_flattened(curve(72, 48, 24, 20), 2, rise=4), curve_flattened(curve(76, 92, 100, 96, 96), 2, rise=4)
        (True, True)
        >>> curve_flattened(curve(0, 4, 8, 4), 2, rise=4), curve_flattened(curve(0, 4, 8, 4), 2, rise=4, floor=10)
        (True, False)
    """
    if window < 1 or len(history) < window:
        return False
    rates = [100 * h["success_rate"] for h in history]
    last = rates[-window:]
    if max(last) - min(last) > points + 1e-9 or sum(last) / window < (floor or 0.0) - 1e-9:
        return False
    if rise is None:
        return True
    if any("step" not in h for h in history):
        raise ValueError("curve_flattened(rise=...) compares thirds of the updates: give each evaluation its 'step' (the trainer's history has it)")
    end = history[-1]["step"]
    late = [r for h, r in zip(history, rates) if h["step"] > 2 * end / 3]
    middle = [r for h, r in zip(history, rates) if end / 3 < h["step"] <= 2 * end / 3]
    return bool(middle) and sum(late) / len(late) - sum(middle) / len(middle) <= rise + 1e-9
