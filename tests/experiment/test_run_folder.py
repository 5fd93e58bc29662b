import json
from types import SimpleNamespace

import pytest

from torchrl_vg.experiment import RunFolder
from torchrl_vg.trainers import RunLockedError


def _cfg(out, **run):
    return {"run": {"out_dir": str(out), "resume": False, "eval_only": False, **run}, "env": {"task": "door-open-v3"}}


def _checkpoint(out):
    (out / "checkpoints").mkdir(parents=True)
    (out / "checkpoints" / "trainer.pt").write_bytes(b"")


class FakeTrainer:
    """What RunFolder reads of a trainer: load_checkpoint, history, collector, buffer, checkpoint_dir."""

    def __init__(self, out, history):
        self.history, self.loaded, self.checkpoint_dir = history, [], out / "checkpoints"
        self.collector = SimpleNamespace(shut=False, summary=lambda: {"open the door": {"video_episodes": 2}})
        self.collector.shutdown = lambda: setattr(self.collector, "shut", True)
        self.buffer = SimpleNamespace(stats=lambda: {"random": 4})

    def load_checkpoint(self, *, replay):
        self.loaded.append(replay)


def test_a_new_run_needs_an_unused_folder_and_holds_its_lock(tmp_path):
    out = tmp_path / "run"
    folder = RunFolder.open(_cfg(out, seed=3))
    assert folder.again is None and json.loads((out / "config.json").read_text())["run"]["seed"] == 3
    with pytest.raises(RunLockedError, match="is in use by process"):
        RunFolder.open(_cfg(out))
    folder.close()
    _checkpoint(out)
    with pytest.raises(FileExistsError, match="already holds a run: add resume=true"):
        RunFolder.open(_cfg(out))


def test_resume_and_eval_only_need_a_checkpoint(tmp_path):
    for word in ("resume", "eval_only"):
        with pytest.raises(FileNotFoundError, match=f"{word}=true: out_dir=.* has no checkpoint"):
            RunFolder.open(_cfg(tmp_path, **{word: True}))


def test_resume_loads_the_checkpoint_then_writes_the_config_and_finish_writes_results(tmp_path, caplog):
    _checkpoint(tmp_path)
    resumed = RunFolder.open(_cfg(tmp_path, resume=True, seed=1))
    assert resumed.again == "resume=true" and not (tmp_path / "config.json").exists()  # written once the checkpoint loads
    trainer = FakeTrainer(tmp_path, [{"iteration": 0, "success_rate": 0.0}, {"iteration": 4, "success_rate": 0.5}])
    resumed.resume(trainer)
    assert trainer.loaded == [True] and json.loads((tmp_path / "config.json").read_text())["run"]["resume"] is False
    with caplog.at_level("INFO"):
        summary = resumed.finish(trainer)
    assert trainer.collector.shut and summary["final"] == {"iteration": 4, "success_rate": 0.5}
    assert json.loads((tmp_path / "results.json").read_text()) == summary and summary["buffer"] == {"random": 4}
    assert "final success rate 50%" in caplog.text
    RunFolder.open(_cfg(tmp_path, resume=True)).close()  # finish freed the folder

    scored = RunFolder.open(_cfg(tmp_path, eval_only=True))  # no lock, the config.json of the run kept
    (tmp_path / "config.json").write_text("{}")
    other = FakeTrainer(tmp_path, [])
    scored.resume(other)
    assert other.loaded == [False] and (tmp_path / "config.json").read_text() == "{}"


def test_an_interrupted_run_is_told_to_resume_only_when_it_has_a_checkpoint(tmp_path):
    from pathlib import Path

    import torchrl_vg

    config = Path(torchrl_vg.__file__).parents[1] / "configs" / "metaworld_door_open.yaml"
    words = ["preset=smoke", f"out_dir={tmp_path}"]
    assert RunFolder.resume_hint(config, words).startswith("no checkpoint was written yet, so there is nothing to resume")
    _checkpoint(tmp_path)
    assert RunFolder.resume_hint(config, words) == "add resume=true to the same command to continue from its checkpoint"
    assert RunFolder.resume_hint(config, ["preset=smok"]) == "nothing ran, so there is nothing to resume"


@pytest.mark.metaworld
def test_a_run_without_checkpoints_is_warned_that_it_cannot_be_resumed(tmp_path, caplog):
    from pathlib import Path

    import torchrl_vg
    from torchrl_vg.experiment import load_run_config, make_experiment

    config = Path(torchrl_vg.__file__).parents[1] / "configs" / "metaworld_door_open.yaml"
    for every, warned in ((0, True), (6, False)):
        caplog.clear()
        with caplog.at_level("WARNING"):
            x = make_experiment(load_run_config(config, ["preset=smoke", f"train.ckpt_every={every}", f"out_dir={tmp_path / str(every)}"]))
            x.shutdown()
        assert any("train.ckpt_every=0: no checkpoint is written" in r.getMessage() for r in caplog.records) is warned
