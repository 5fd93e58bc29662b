"""A run's folder (``run.out_dir``): one run per folder, the checks before any long phase, its config and results.

A new run needs a folder without a checkpoint; ``resume=true`` and ``eval_only=true`` need one. A run
that trains holds the folder's :class:`~torchrl_vg.trainers.RunLock` until it has written its results
(``eval_only`` only reads). The folder keeps ``config.json`` (the config the run goes on with:
written at the start of a new run, once the checkpoint has loaded for a resumed one) and, at the
end, ``results.json`` (the last evaluation, the exploration, the buffer and the history).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from torchrl_vg.experiment.run_config import load_run_config, save_config
from torchrl_vg.trainers import RunLock, VideoGuidedTrainer, checkpoint_folder

logger = logging.getLogger(__name__)


class RunFolder:
    """The folder of a run with a checked config (see :func:`~torchrl_vg.experiment.load_run_config`); open it with
    :meth:`open`.

    Attributes:
        path: ``run.out_dir``.
        again: ``"resume=true"``, ``"eval_only=true"`` or ``None`` (a new run).

    Examples:
        >>> import tempfile
        >>> cfg = {"run": {"out_dir": tempfile.mkdtemp(), "resume": False, "eval_only": False}}
        >>> folder = RunFolder.open(cfg)  # a new run: locked, config.json written
        >>> folder.again, sorted(p.name for p in folder.path.iterdir())
        (None, ['config.json', 'run.lock'])
        >>> folder.close()  # the run's end (finish() closes it): the folder is free
        >>> try:
        ...     RunFolder.open({"run": {**cfg["run"], "resume": True}})
        ... except FileNotFoundError as err:
        ...     print(str(err).split(":")[0])
        resume=true
    """

    def __init__(self, cfg: dict[str, Any], again: str | None, lock: RunLock | None) -> None:
        self.cfg, self.again, self._lock = cfg, again, lock
        self.path = Path(cfg["run"]["out_dir"])

    @classmethod
    def open(cls, cfg: dict[str, Any]) -> RunFolder:
        """Takes the folder's lock (unless ``eval_only``), checks it (a run to continue needs its checkpoint, a new
        one an unused folder) and writes a new run's ``config.json``. See the class example.

        Raises:
            FileNotFoundError: ``resume`` or ``eval_only`` without a checkpoint.
            FileExistsError: a new run in a folder that holds one.
            torchrl_vg.trainers.RunLockedError: another process trains there.
        """
        run = cfg["run"]
        out, saved = Path(run["out_dir"]), Path(run["out_dir"]) / "config.json"
        # one training run per folder (a lock file the OS frees when its process ends, however it ends); eval_only only reads
        lock = None if run["eval_only"] else RunLock(out).acquire()
        has_checkpoint = checkpoint_folder(out) is not None
        again = "eval_only=true" if run["eval_only"] else "resume=true" if run["resume"] else None
        if again and not has_checkpoint:
            raise FileNotFoundError(f"{again}: out_dir={out} has no checkpoint (checkpoints/trainer.pt); drop {again} to start a run there")
        if again and not saved.is_file():
            logger.warning("%s: %s is missing, so this command line's config is used as it is", again, saved)
        if not again and has_checkpoint:
            raise FileExistsError(f"out_dir={out} already holds a run: add resume=true to continue it, eval_only=true to score it, "
                                  "or give another out_dir")
        out.mkdir(parents=True, exist_ok=True)
        if not again:  # a resumed run's config.json is rewritten once its checkpoint has loaded; eval_only keeps the run's own
            save_config(cfg, saved)
        return cls(cfg, again, lock)

    @staticmethod
    def resume_hint(config: str | Path, argv: list[str], **load_kwargs) -> str:
        """What to tell a user whose run (``config`` and the words ``argv``, as given to
        :func:`~torchrl_vg.experiment.load_run_config` with ``load_kwargs``) was interrupted: add ``resume=true`` when
        its folder holds a checkpoint, else run the command again (nothing to resume before the first checkpoint).

        Examples:
            >>> import tempfile, torchrl_vg
            >>> config = Path(torchrl_vg.__file__).parents[1] / "configs" / "metaworld_door_open.yaml"
            >>> RunFolder.resume_hint(config, ["preset=smoke", f"out_dir={tempfile.mkdtemp()}"])
            'no checkpoint was written yet, so there is nothing to resume: run the same command again to start over'
        """
        try:
            out = Path(load_run_config(config, argv, **load_kwargs)["run"]["out_dir"])
        except Exception:  # noqa: BLE001 - the words were refused before anything ran: nothing to resume either
            return "nothing ran, so there is nothing to resume"
        if checkpoint_folder(out) is None:
            return "no checkpoint was written yet, so there is nothing to resume: run the same command again to start over"
        return "add resume=true to the same command to continue from its checkpoint"

    def resume(self, trainer: VideoGuidedTrainer) -> None:
        """Loads the run's checkpoint into ``trainer`` when the run goes on (``resume``; ``eval_only`` without the replay
        buffer, gigabytes for the paper preset) and then writes the config it goes on with; a new run: nothing.
        (``tests/experiment/test_run_folder.py`` runs it.)"""
        if self.again:
            trainer.load_checkpoint(replay=not self.cfg["run"]["eval_only"])  # evaluating needs no replay buffer
        if self.again == "resume=true":  # loaded: the config it goes on with
            save_config(self.cfg, self.path / "config.json")

    def finish(self, run) -> dict[str, Any]:
        """Stops the run's worker processes (``run``: an :class:`~torchrl_vg.experiment.Experiment`, or its trainer: then
        only the collector's), frees the folder and writes ``results.json``: ``final`` (the last evaluation),
        ``exploration`` (the collector's summary), ``exploration_curve`` (task -> ``[iteration, success]`` of each
        video-guided episode, in order), ``buffer`` and ``history``; returns it.
        (``tests/experiment/test_run_folder.py`` runs it.)"""
        trainer = getattr(run, "trainer", run)
        collector, history = trainer.collector, trainer.history
        if run is not trainer:
            run.shutdown()
        elif collector is not None:
            collector.shutdown()
        self.close()
        final = history[-1] if history else {}
        stats = getattr(collector, "stats", {})
        summary = {"final": final, "exploration": collector.summary() if collector is not None else {},
                   "exploration_curve": {task: [[int(i), bool(ok)] for i, ok in modes["video"].history] for task, modes in stats.items()},
                   "buffer": trainer.buffer.stats(), "history": history}
        (self.path / "results.json").write_text(json.dumps(summary, indent=2, default=str))
        logger.info("final success rate %s", f"{100 * final['success_rate']:.0f}%" if final else "n/a (no evaluation)")
        logger.info("results: %s; curve: %s; videos: %s; checkpoints: %s", (self.path / "results.json").resolve(),
                    (self.path / "success_curve.png").resolve(), (self.path / "eval").resolve(), trainer.checkpoint_dir.resolve())
        return summary

    def close(self) -> None:
        """Frees the folder's lock (a no-op when not held). See the class example."""
        if self._lock is not None:
            self._lock.release()
