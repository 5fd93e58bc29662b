"""The training loop of Algorithm 1: bootstrap, warm start, then collect-and-update.

::

    collector.bootstrap()                       # n_r random episodes per task
    for step in 1 .. warm_start_steps:          # N_r updates on random data only
        update(buffer.sample())
    for i in 1 .. iterations:                   # Algorithm 1
        collector.step(i)                       # video-guided every q_v, n_r' random every q_r
        update(buffer.sample())                 # diffusion loss on (x_t, a_{t:t+h}, x_{t+h})
        every eval_every: evaluate the EMA policy; every ckpt_every: checkpoint

An update is AdamW (lr 1e-4), gradient-norm clipping (1.0) and an EMA step. A checkpoint holds
everything a killed run needs to continue as if it never stopped: the network, the optimiser, the
EMA, the replay buffer, the collector's schedule and generators, the global RNG states and the
evaluation history. TorchRL's own ``Trainer`` is built around a collector that yields every
iteration; Algorithm 1 collects only every q_v / q_r updates and trains from a replay of relabelled
slices, so this loop is written out here (it stays short and readable).
"""

from __future__ import annotations

import json
import logging
import os
import random
import shutil
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.objectives.common import LossModule

from torchrl_vg.acceleration import autocast, grad_scaler, resolve_autocast_dtype
from torchrl_vg.collectors.video_guided_collector import VideoGuidedCollector
from torchrl_vg.data.hindsight_replay_buffer import HindsightReplayBuffer
from torchrl_vg.evaluation.evaluate import plot_success_curves
from torchrl_vg.modules.ema import PolicyEMA
from torchrl_vg.progress import BudgetProgress

logger = logging.getLogger(__name__)

CHECKPOINT_FILE = "trainer.pt"


def checkpoint_folder(out_dir: str | Path) -> Path | None:
    """The folder of the trainer checkpoint of the run in ``out_dir`` (``checkpoints/``), or ``None``
    when it has none. A kill between the two renames of :meth:`VideoGuidedTrainer.save_checkpoint`
    leaves the only checkpoint in ``checkpoints.old``: it is put back first.

    Examples:
        >>> import tempfile
        >>> checkpoint_folder(tempfile.mkdtemp()) is None
        True
    """
    out = Path(out_dir)
    final, old = out / "checkpoints", out / "checkpoints.old"
    if not (final / CHECKPOINT_FILE).exists() and (old / CHECKPOINT_FILE).exists():
        shutil.rmtree(final, ignore_errors=True)
        old.rename(final)
    return final if (final / CHECKPOINT_FILE).exists() else None


def _rng_state() -> dict:
    np_state = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        # the GPUs' generators too (diffusion noise, dropout): a resumed GPU run draws what it would have
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "python": [list(random.getstate()[1]), random.getstate()[0], random.getstate()[2]],
        "numpy": [np_state[0], torch.from_numpy(np_state[1].astype(np.int64)), *map(float, np_state[2:])],
    }


def _set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    cuda = state.get("cuda", [])  # older checkpoints and CPU runs have none
    if cuda and torch.cuda.is_available() and len(cuda) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all(cuda)
    ints, version, gauss = state["python"]
    random.setstate((version, tuple(ints), gauss))
    name, keys_, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((name, keys_.numpy().astype(np.uint32), int(pos), int(has_gauss), cached))


def _stop_on_signals(request_stop: Callable[[], None]) -> dict:
    """Routes SIGINT and SIGTERM to ``request_stop`` (a second one raises ``KeyboardInterrupt`` at once);
    returns the handlers to restore. Signals can only be caught in the main thread: elsewhere, nothing.

    Written by hand: TorchRL's trainers have no graceful stop that keeps a resumable checkpoint.
    """
    if threading.current_thread() is not threading.main_thread():
        return {}
    fired = []

    def handler(signum, frame):
        if fired:
            raise KeyboardInterrupt(f"{signal.Signals(signum).name} again: stopped at once")
        fired.append(signum)
        logger.warning("%s: stopping at the end of this step with a checkpoint (send it again to stop at once)", signal.Signals(signum).name)
        request_stop()

    return {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}


class VideoGuidedTrainer:
    """Runs Algorithm 1 on a :class:`~torchrl_vg.collectors.VideoGuidedCollector` and its buffer.

    Args:
        loss_module: the policy's loss (:class:`~torchrl_vg.objectives.ChunkedDiffusionLoss`, or
            :class:`~torchrl_vg.objectives.GoalConditionedBCLoss` for the single-action ablation);
            its ``actor`` is the network trained.
        collector: the collector, built with ``policy`` = the env policy of ``ema.module``; ``None``
            trains offline on what ``buffer`` holds (the behaviour-cloning baselines on demos).
        buffer: the replay buffer the collector fills.
        ema: the :class:`~torchrl_vg.modules.PolicyEMA` of ``loss_module.actor``; its module acts
            in video-guided rollouts and evaluations.

    Keyword Args:
        env_policy: the policy acting in envs, built on ``ema.module`` (``ema.module.as_multistep()``
            for the chunked actor, the collector's ``policy``); default ``ema.module`` itself (the
            single-action actor).
        warm_start_steps: updates on the random bootstrap data before Algorithm 1 (N_r).
        iterations: Algorithm 1 iterations (N).
        lr, weight_decay, grad_clip: AdamW and clipping (the paper: 1e-4, -, 1.0).
        evaluate_fn: ``(policy, iteration) -> {"success_rate": float, ...}`` (see
            :func:`~torchrl_vg.evaluation.evaluate_tasks`); ``None`` disables evaluation.
        eval_every: iterations between evaluations (also one after the warm start and one at the
            end); 0 disables.
        eval_after_warm_start: whether the evaluation at iteration 0 (right after the warm start) runs; ``False``
            keeps a short budget's time for exploration when an evaluation is long (LIBERO's 4 tasks x 25 episodes).
        ckpt_every: updates between checkpoints (also one at the end); 0 disables.
        out_dir: where ``checkpoints/``, ``history.json`` and ``success_curve.png`` go.
        loggers: TorchRL loggers (``CSVLogger``, ``WandbLogger``) receiving the scalars.
        log_every: updates between logged losses.
        time_budget_s: stop after this much wall time (bootstrap included, over resumes), with a
            last evaluation and checkpoint; ``None``: run all the iterations.
        precision: the loss's forward pass in the updates: ``"fp32"``, ``"bf16"`` (autocast; the
            weights, the optimiser and the loss stay float32), ``"fp16"`` (autocast with a loss
            scaler, for GPUs without bf16) or ``"auto"`` (bf16 where the device runs it in hardware,
            fp16 on such GPUs; see :mod:`torchrl_vg.acceleration`). Acting in envs stays float32
            (timings: ``bench/policy_speed.py``).
        progress: show a tqdm bar.
        refiner: a :class:`~torchrl_vg.video.refine.VideoModelRefiner` that sees every video-guided episode
            :meth:`collect` runs and fine-tunes the collector's video model on the successful ones on its schedule
            (its stats logged with the step's, its state in the checkpoint); ``None``: the video model stays frozen.

    Examples:
        >>> import functools, tempfile
        >>> from torchrl_vg.collectors import VideoGuidedCollector
        >>> from torchrl_vg.data import HindsightReplayBuffer
        >>> from torchrl_vg.envs import make_metaworld_env
        >>> from torchrl_vg.modules import ChunkedDiffusionActor, PolicyEMA
        >>> from torchrl_vg.objectives import ChunkedDiffusionLoss
        >>> from torchrl_vg.video import OracleVideoModel
        >>> make = functools.partial(make_metaworld_env, "door-open-v3", image_size=16, max_episode_steps=10, sim_state=True, state="full")
        >>> actor = ChunkedDiffusionActor(make().action_spec, image_size=16, horizon=4, n_action_steps=2, preset="small")
        >>> ema = PolicyEMA(actor)
        >>> policy = ema.module.as_multistep()
        >>> buffer = HindsightReplayBuffer({"random": 20, "video": 20}, horizon=4, batch_size=8, random_fraction=0.3, max_episode_steps=10)
        >>> def new_collector():  # a trainer shuts its collector down at its last step (its envs closed)
        ...     return VideoGuidedCollector({"open the door": make}, OracleVideoModel(image_size=16), policy, buffer,
        ...         episode_steps=10, n_random_init=2, random_every=3, video_every=2, steps_per_subgoal=3)
        >>> collector = new_collector()
        >>> with tempfile.TemporaryDirectory() as out:
        ...     trainer = VideoGuidedTrainer(ChunkedDiffusionLoss(actor), collector, buffer, ema, env_policy=policy,
        ...         warm_start_steps=2, iterations=4, ckpt_every=3, out_dir=out, progress=False)
        ...     _ = trainer.train()
        ...     (trainer.step, trainer.iteration, collector.summary()["open the door"]["video_episodes"])
        (6, 4, 2)

        The phases of :meth:`train` written out (``examples/metaworld_door_open.py`` runs them so):

        >>> collector = new_collector()
        >>> with tempfile.TemporaryDirectory() as out:
        ...     trainer = VideoGuidedTrainer(ChunkedDiffusionLoss(actor), collector, buffer, ema, env_policy=policy,
        ...         warm_start_steps=2, iterations=4, out_dir=out, progress=False)
        ...     trainer.bootstrap()  # n_r random episodes per task
        ...     for step in trainer.steps():  # the warm start's updates, then Algorithm 1's iterations
        ...         metrics = trainer.collect()  # on the schedule, after the warm start
        ...         metrics.update(trainer.update())  # a gradient step on a replay batch
        ...         trainer.finish_step(metrics)  # logs, evaluation and checkpoint on their schedules
        ...     (trainer.step, trainer.iteration)
        (6, 4)

        A stop request (what Ctrl-C and ``kill`` send, see :meth:`request_stop`) checkpoints its step:

        >>> def evaluate_fn(policy, iteration):  # e.g. a user's hook asking to stop at iteration 3 (step 2 + 3)
        ...     if iteration == 3:
        ...         trainer.request_stop()
        ...     return {"success_rate": 0.0}
        >>> collector = new_collector()
        >>> with tempfile.TemporaryDirectory() as out:
        ...     trainer = VideoGuidedTrainer(ChunkedDiffusionLoss(actor), collector, buffer, ema, env_policy=policy,
        ...         warm_start_steps=2, iterations=8, evaluate_fn=evaluate_fn, eval_every=3, out_dir=out, progress=False)
        ...     try:
        ...         trainer.train()
        ...     except KeyboardInterrupt:
        ...         print(trainer.step, checkpoint_folder(out).name)
        5 checkpoints
        >>> collector.shutdown()

        ``examples/metaworld_door_open.py`` runs the whole method with evaluations and loggers.
    """

    def __init__(
        self,
        loss_module: LossModule,
        collector: VideoGuidedCollector | None,
        buffer: HindsightReplayBuffer,
        ema: PolicyEMA,
        *,
        env_policy: TensorDictModuleBase | None = None,
        warm_start_steps: int = 10_000,
        iterations: int = 200_000,
        lr: float = 1e-4,
        weight_decay: float = 1e-6,
        grad_clip: float | None = 1.0,
        evaluate_fn: Callable[[TensorDictModuleBase, int], dict] | None = None,
        eval_every: int = 0,
        eval_after_warm_start: bool = True,
        ckpt_every: int = 0,
        out_dir: str | Path = "runs/train",
        loggers: Sequence = (),
        log_every: int = 50,
        time_budget_s: float | None = None,
        precision: str = "fp32",
        progress: bool = True,
        refiner=None,
    ) -> None:
        for name, value in (("warm_start_steps", warm_start_steps), ("iterations", iterations), ("eval_every", eval_every), ("ckpt_every", ckpt_every)):
            if not (isinstance(value, int) and value >= 0):
                raise ValueError(f"{name}={value!r} must be an int >= 0")
        if not (isinstance(log_every, int) and log_every >= 1):
            raise ValueError(f"log_every={log_every!r} must be an int >= 1 (updates between logged losses)")
        self.loss_module, self.collector, self.buffer, self.ema = loss_module, collector, buffer, ema
        self.actor = loss_module.actor
        self.device = next(self.actor.parameters()).device
        self.autocast_dtype = resolve_autocast_dtype(precision, self.device)
        self.scaler = grad_scaler(self.device, self.autocast_dtype)  # float16 only: the loss scaled against underflow
        self.optimizer = torch.optim.AdamW(self.actor.parameters(), lr=lr, weight_decay=weight_decay)
        self.grad_clip = grad_clip
        self.warm_start_steps, self.iterations = warm_start_steps, iterations
        self.evaluate_fn, self.eval_every, self.ckpt_every = evaluate_fn, eval_every, ckpt_every
        self.eval_after_warm_start = bool(eval_after_warm_start)
        self.out_dir = Path(out_dir)
        self._replay_missing = False  # set by load_checkpoint(replay=False): save_checkpoint then refuses
        self._stop_requested = False  # set by request_stop (or SIGINT / SIGTERM) while train() runs
        self._end_early = False  # set by end_early: steps() ends after this step
        self._clock_start: float | None = None  # set by bootstrap(): the time budget counts from there
        self._start_time, self._last_rate = 0.0, float("nan")  # the wall clock's zero and the last success rate, in steps()
        self._step_end: dict = {"metrics": {}, "saved": False, "out_of_time": False}  # what finish_step() leaves to steps()
        self.loggers, self.log_every, self.progress = list(loggers), log_every, progress
        self.time_budget_s = time_budget_s
        self._env_policy = env_policy
        self.refiner = refiner
        #: updates done (warm start and Algorithm 1 together)
        self.step = 0
        self.bootstrapped = False
        #: one dict per evaluation: iteration, step, frames, wall_time, success_rate (+ per task)
        self.history: list[dict] = []
        self.wall_time = 0.0  # seconds of training so far, over resumes

    # -- pieces -----------------------------------------------------------------------------------
    @property
    def iteration(self) -> int:
        """Algorithm 1 iterations done (0 during the warm start)."""
        return max(0, self.step - self.warm_start_steps)

    @property
    def total_steps(self) -> int:
        return self.warm_start_steps + self.iterations

    def env_policy(self) -> TensorDictModuleBase:
        """The EMA policy as it acts in envs, with the latest averaged weights copied in."""
        module = self.ema.module  # syncs the average into the acting copy
        return module if self._env_policy is None else self._env_policy

    def frames(self) -> int:
        """Environment frames collected so far (all tasks and modes)."""
        if self.collector is None:
            return 0
        return sum(s.frames for modes in self.collector.stats.values() for s in modes.values())

    def update(self) -> dict[str, float]:
        """One gradient step on a replay batch; returns the losses and the gradient norm."""
        self.actor.train()
        with autocast(self.device, self.autocast_dtype):
            losses = self.loss_module(self.buffer.sample().to(self.device))
        loss = sum(v for k, v in losses.items() if k.startswith("loss"))
        self.optimizer.zero_grad(set_to_none=True)
        self.scaler.scale(loss).backward()
        self.scaler.unscale_(self.optimizer)  # clip the true gradients (a no-op unless float16)
        grad_norm = torch.nn.utils.clip_grad_norm_(self.actor.parameters(), self.grad_clip if self.grad_clip else float("inf"))
        self.scaler.step(self.optimizer)  # float16: skipped when the scaled gradients overflowed
        self.scaler.update()
        self.ema.step()
        return {"loss": float(loss.detach()), "grad_norm": float(grad_norm)}

    def _log(self, metrics: dict[str, float], step: int) -> None:
        for lg in self.loggers:
            for name, value in metrics.items():
                lg.log_scalar(name, value, step=step)

    def run_evaluation(self) -> dict:
        """Evaluates the EMA policy now and appends the result to :attr:`history`."""
        policy = self.env_policy()
        self.actor.eval()
        result = dict(self.evaluate_fn(policy, self.iteration))
        entry = {"iteration": self.iteration, "step": self.step, "frames": self.frames(), "wall_time": round(self.wall_time, 1), **result}
        self.history.append(entry)
        self._log({f"eval/{k}": v for k, v in result.items() if isinstance(v, (int, float))}, self.step)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        (self.out_dir / "history.json").write_text(json.dumps(self.history, indent=2))
        plot_success_curves(self.history, self.out_dir / "success_curve.png")
        logger.info("eval at iteration %d (%d frames): success %.0f%%", self.iteration, entry["frames"], 100 * result["success_rate"])
        return entry

    # -- the loop ---------------------------------------------------------------------------------
    def train(self, *, max_steps: int | None = None) -> list[dict]:
        """Runs (or continues) training to the end, or until ``max_steps`` updates in total: the phases below,
        as ``examples/metaworld_door_open.py`` writes them out.

        Returns:
            the evaluation history.
        """
        self.bootstrap()
        for _ in self.steps(max_steps=max_steps):
            metrics = self.collect()
            metrics.update(self.update())
            self.finish_step(metrics)
        return self.history

    def bootstrap(self) -> None:
        """Algorithm 1's first phase: ``n_random_init`` random episodes per task into the buffer, once per run (a
        resumed run has them; nothing offline or once the time budget is used up). The time budget counts from here.
        See the class's example of the phases."""
        self._clock_start = time.perf_counter() - self.wall_time
        if self.bootstrapped or self.collector is None or self._budget_used_up():
            return
        logger.info("bootstrapping: %d random episodes per task", self.collector.n_random_init)
        self.collector.bootstrap(progress=self.progress)
        self.bootstrapped = True

    def _budget_used_up(self) -> bool:
        return self.time_budget_s is not None and self.wall_time >= self.time_budget_s

    def steps(self, *, max_steps: int | None = None) -> Iterator[int]:
        """The updates left, one :attr:`step` at a time (the warm start's, then Algorithm 1's iterations), each to be
        run as :meth:`collect`, :meth:`update`, :meth:`finish_step`; with a tqdm bar, the time budget (the last
        step is the one that reaches it) and SIGINT / SIGTERM (see :meth:`request_stop`). A finished run, resumed (its
        budget used up, or every step done), gets none: only its final evaluation, if that one died. See the class's
        example of the phases."""
        if self._budget_used_up() or self.step >= self.total_steps:  # a finished run, resumed: no extra update
            if self._final_evaluation_missing():  # its final evaluation died (out of memory, a kill): run it now
                logger.info("the run is finished (step %d) but its final evaluation is missing: evaluating", self.step)
                self._finish_training(evaluate=True, save=False, resumed=True)
            else:
                logger.info("the run is finished (step %d, %.0f s trained): nothing to do; give a larger time budget or more "
                            "iterations to go on", self.step, self.wall_time)
            return
        stop = self.total_steps if max_steps is None else min(max_steps, self.total_steps)
        self._start_time = self._clock_start if self._clock_start is not None else time.perf_counter() - self.wall_time
        self._clock_start = None
        # steps out of total_steps, or the time budget's minutes when the steps would outlast it
        bar = BudgetProgress(self.total_steps, step=self.step, budget_s=self.time_budget_s,
                             elapsed_s=time.perf_counter() - self._start_time, desc="train", disable=not self.progress)
        self._last_rate = self.history[-1]["success_rate"] if self.history else float("nan")
        self._stop_requested = False
        self._end_early = False
        previous_handlers = _stop_on_signals(self.request_stop)
        try:
            while self.step < stop:
                self.step += 1
                self._step_end = {"metrics": {}, "saved": False, "out_of_time": False}
                yield self.step
                bar.update(elapsed_s=time.perf_counter() - self._start_time)
                phase = "warm" if self.step <= self.warm_start_steps else f"it {self.iteration}"
                loss = self._step_end["metrics"].get("loss", float("nan"))
                bar.set_postfix_str(f"step {self.step} {phase} loss {loss:.4f} success {100 * self._last_rate:.0f}%", refresh=False)
                if self._stop_requested:  # at a step's end, so that the checkpoint is one an uninterrupted run passes through
                    folder = self.checkpoint_dir if self._step_end["saved"] else self.save_checkpoint()
                    logger.warning("stopped at step %d (iteration %d) on request; %s holds it: resume (resume=true) continues from there",
                                   self.step, self.iteration, folder)
                    raise KeyboardInterrupt(f"training stopped at step {self.step}; checkpoint in {folder}")
                if self._step_end["out_of_time"]:
                    logger.info("time budget of %.0f s reached at step %d (iteration %d)", self.time_budget_s, self.step, self.iteration)
                    break
                if self._end_early:  # after the stop check: a stop asked in this step's evaluation still stops the caller
                    break
        finally:
            bar.close()
            for sig, handler in previous_handlers.items():
                signal.signal(sig, handler)

    def collect(self) -> dict[str, float]:
        """This step's exploration, with the latest EMA weights: after the warm start ``collector.step(iteration)`` (a
        video-guided episode per task every q_v, n_r' random ones every q_r); while the buffer has nothing to sample
        (no bootstrap, an ablation), first a video-guided episode of the untrained policy. Returns the collection's
        metrics (none when nothing ran). See the class's example of the phases."""
        metrics: dict[str, float] = {}
        if self.collector is None:
            return metrics
        before = None if self.refiner is None else self.refiner.video_counts(self.collector)
        if self.buffer.n_sampleable == 0:
            self.env_policy()
            self.collector.collect("video")
        if self.step > self.warm_start_steps:
            tic = time.perf_counter()
            self.env_policy()  # video-guided rollouts act with the latest EMA weights
            done = self.collector.step(self.iteration)
            if done["video"] or done["random"]:
                metrics["time/collect_s"] = time.perf_counter() - tic
                for task, s in self.collector.summary().items():
                    metrics[f"explore/{task}/video_success_rate"] = s["video_success_rate"]
                metrics["frames"] = self.frames()
        if self.refiner is not None:  # the finished video-guided episodes, and a fine-tuning round when one is due
            metrics.update(self.refiner.observe_collection(self.collector, self.buffer, before))
        return metrics

    def finish_step(self, metrics: dict[str, float]) -> None:
        """A step's bookkeeping, inside :meth:`steps`: its wall time, its ``metrics`` logged (every ``log_every`` updates
        and at every collection), an evaluation every ``eval_every`` iterations and a checkpoint every ``ckpt_every``
        updates (both also at the last step and at the end of the time budget). At the last step the checkpoint is
        written, then the collector is shut down (its envs closed: nothing collects after it), then the final
        evaluation runs, so a final evaluation that dies loses no update and a resumed run runs it. See the class's
        example of the phases."""
        self.wall_time = time.perf_counter() - self._start_time
        if self.step % self.log_every == 0 or metrics.keys() - {"loss", "grad_norm"}:
            metrics["iteration"] = self.iteration
            self._log(metrics, self.step)
        out_of_time = self._budget_used_up()
        last = self.step == self.total_steps or out_of_time
        evaluate_now = self.evaluate_fn is not None and self.eval_every and (
            (self.step >= self.warm_start_steps and self.iteration % self.eval_every == 0
             and (self.iteration > 0 or self.eval_after_warm_start)) or last
        )
        saved = bool(self.ckpt_every and (self.step % self.ckpt_every == 0 or last))
        if last:
            self._finish_training(evaluate=evaluate_now, save=saved)
        else:
            if evaluate_now:
                self._last_rate = self.run_evaluation()["success_rate"]
            if saved:
                self.save_checkpoint()
        self._step_end = {"metrics": metrics, "saved": saved, "out_of_time": out_of_time}

    def _finish_training(self, *, evaluate: bool, save: bool, resumed: bool = False) -> None:
        """The last step's end: the checkpoint written (``save``), the exploration's envs closed (nothing collects after
        it, and LIBERO's hold over a gigabyte each: with them the final evaluation's envs ran a run out of memory),
        then the final evaluation and the checkpoint's trainer state again (its history). A final evaluation that dies
        (out of memory, a kill) so loses no update, and a resumed run runs it (:meth:`steps`, ``resumed=True``: the
        checkpoint it loaded is its state, so only the trainer's state is written again, not the replay buffer)."""
        if save:
            self.save_checkpoint()
        if self.collector is not None:
            self.collector.shutdown()
        if evaluate:
            self._last_rate = self.run_evaluation()["success_rate"]
            if (save or resumed) and (self.checkpoint_dir / CHECKPOINT_FILE).exists():
                self._save_trainer_state()

    def _final_evaluation_missing(self) -> bool:
        """Whether a finished run (resumed) lacks the evaluation of its last step (it died: out of memory, a kill)."""
        return bool(self.evaluate_fn is not None and self.eval_every and self.step > 0
                    and (not self.history or self.history[-1]["step"] != self.step))

    def request_stop(self) -> None:
        """Asks a running :meth:`train` to stop at the end of the current step (after an evaluation that
        is running): it writes a checkpoint there and raises ``KeyboardInterrupt``, and a resumed run
        continues from that step, losing no update. While :meth:`train` runs in the main thread, SIGINT
        (Ctrl-C) and SIGTERM (``kill``) call it; a second signal stops at once (the last periodic
        checkpoint stays).

        See the class's last example (a stop asked from an evaluation hook).
        """
        self._stop_requested = True

    def end_early(self) -> None:
        """Makes :meth:`steps` end after the current step (a caller's own stopping rule, such as a flattened evaluation
        curve), without the last step's work: no final checkpoint (unless ``ckpt_every`` falls on it), no final
        evaluation, no collector shutdown; the caller owns those. A stop request (:meth:`request_stop`, SIGINT / SIGTERM)
        of the same step still wins: it writes its checkpoint and raises ``KeyboardInterrupt``, so that the caller
        stops too. The flag lasts one :meth:`steps` call. Used by :func:`~torchrl_vg.baselines.train_baseline`, whose
        example shows the phases it ends."""
        self._end_early = True

    # -- checkpoints ------------------------------------------------------------------------------
    @property
    def checkpoint_dir(self) -> Path:
        return self.out_dir / "checkpoints"

    def state_dict(self) -> dict:
        """The trainer's state without the replay buffer (saved next to it, see :meth:`save_checkpoint`)."""
        return {
            "actor": self.actor.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "grad_scaler": self.scaler.state_dict(),  # {} unless float16
            "ema": self.ema.state_dict(),
            "collector": self.collector.state_dict() if self.collector is not None else {},
            "step": self.step,
            "bootstrapped": self.bootstrapped,
            "history": json.dumps(self.history),
            "wall_time": self.wall_time,
            "rng": _rng_state(),
            "loggers": [lg.state_dict() if hasattr(lg, "state_dict") else {} for lg in self.loggers],
            **({} if self.refiner is None else {"refiner": self.refiner.state_dict()}),
        }

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.optimizer.load_state_dict(state["optimizer"])
        if state.get("grad_scaler") and self.scaler.is_enabled():  # checkpoints of earlier versions have none
            self.scaler.load_state_dict(state["grad_scaler"])
        self.ema.load_state_dict(state["ema"])
        if self.collector is not None:
            self.collector.load_state_dict(state["collector"])
        self.step, self.bootstrapped = int(state["step"]), bool(state["bootstrapped"])
        self.history = json.loads(state["history"])
        self.wall_time = float(state["wall_time"])
        if self.refiner is not None and "refiner" in state:  # a run started without refinement has none
            self.refiner.load_state_dict(state["refiner"])
        _set_rng_state(state["rng"])

    def save_checkpoint(self) -> Path:
        """Writes ``checkpoints/`` (trainer state + replay buffer) atomically: a kill during the
        write leaves the previous checkpoint intact."""
        if self._replay_missing:
            raise RuntimeError("this trainer loaded its checkpoint with replay=False: saving would replace the saved replay buffer "
                               "with an empty one; load_checkpoint() with the replay to train on")
        checkpoint_folder(self.out_dir)  # an interrupted write's checkpoints.old back in place, so that it is kept
        final, tmp = self.checkpoint_dir, self.out_dir / "checkpoints.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        torch.save(self.state_dict(), tmp / CHECKPOINT_FILE)
        self.buffer.dumps(tmp / "replay")
        old = self.out_dir / "checkpoints.old"
        shutil.rmtree(old, ignore_errors=True)
        if final.exists():
            final.rename(old)
        tmp.rename(final)
        shutil.rmtree(old, ignore_errors=True)
        logger.info("checkpoint at step %d written to %s", self.step, final)
        return final

    def _save_trainer_state(self) -> None:
        """The trainer's state alone into the checkpoint just written (its replay buffer has not changed), atomically."""
        tmp = self.checkpoint_dir / (CHECKPOINT_FILE + ".tmp")
        torch.save(self.state_dict(), tmp)
        os.replace(tmp, self.checkpoint_dir / CHECKPOINT_FILE)

    def load_checkpoint(self, path: str | Path | None = None, *, replay: bool = True) -> None:
        """Restores a folder written by :meth:`save_checkpoint` (default: this run's, see
        :func:`checkpoint_folder`). Tensors load on the CPU and
        then move to the trainer's devices, so a GPU run's checkpoint resumes on a CPU and back.
        ``replay=False`` skips the replay buffer (to evaluate only: it can be gigabytes); such a
        trainer then refuses :meth:`save_checkpoint`.

        Raises:
            FileNotFoundError: no checkpoint there.
            ValueError: the file is not a readable checkpoint.
        """
        folder = Path(path) if path is not None else checkpoint_folder(self.out_dir) or self.checkpoint_dir
        file = folder / CHECKPOINT_FILE
        if not file.exists():
            raise FileNotFoundError(f"no checkpoint at {file}: nothing to resume or evaluate (drop resume=true / eval_only=true to start fresh)")
        try:
            state = torch.load(file, map_location="cpu", weights_only=True)
        except Exception as err:  # noqa: BLE001 - a damaged file of any kind gets one message
            raise ValueError(f"{file} is not a readable checkpoint ({type(err).__name__}: {err}); delete it to start fresh") from err
        if replay:
            self.buffer.loads(folder / "replay")
        self._replay_missing = not replay  # save_checkpoint refuses to overwrite the saved buffer with this empty one
        self.load_state_dict(state)
        logger.info("resumed from %s at step %d (iteration %d)", folder, self.step, self.iteration)
