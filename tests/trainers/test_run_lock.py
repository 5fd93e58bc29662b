import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from torchrl_vg.trainers import RunLock, RunLockedError
from tests.examples.test_metaworld_door_open import run_example

# the module alone (not the package, whose import takes seconds), holding the lock as a running example does
HOLD = ("import importlib.util, sys, time; spec = importlib.util.spec_from_file_location('run_lock', sys.argv[2]); "
        "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m); lock = m.RunLock(sys.argv[1]).acquire(); "
        "print('held', flush=True); time.sleep(60)")


def _holder(folder):
    module = Path(__file__).resolve().parents[2] / "torchrl_vg" / "trainers" / "run_lock.py"
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(folder), str(module)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_folder_held_by_a_live_process_is_refused_naming_it(tmp_path):
    proc = _holder(tmp_path)
    try:
        with pytest.raises(RunLockedError, match=f"in use by process {proc.pid} on "):
            RunLock(tmp_path).acquire()
    finally:
        proc.kill()
        proc.wait()


def test_the_lock_of_a_killed_process_is_taken_over_with_a_message(tmp_path, caplog):
    proc = _holder(tmp_path)
    os.kill(proc.pid, signal.SIGKILL)  # no clean-up: the lock file still names it
    proc.wait()
    with caplog.at_level(logging.WARNING):
        lock = RunLock(tmp_path).acquire()
    assert lock.held and f"process {proc.pid}" in caplog.text and "taking it over" in caplog.text
    assert (tmp_path / "run.lock").read_text().split()[0] == str(os.getpid())
    lock.release()
    assert (tmp_path / "run.lock").read_text() == ""  # released: nobody named


def test_an_unwritable_folder_is_named(tmp_path):
    if os.geteuid() == 0:
        target = tmp_path / "file"
        target.write_text("x")  # root writes anywhere: a path under a file is unwritable even so
        folder = target / "run"
    else:
        folder = tmp_path / "ro"
        folder.mkdir(mode=0o500)
    with pytest.raises(PermissionError, match=r"cannot be written .*give a writable out_dir"):
        RunLock(folder).acquire()


@pytest.mark.metaworld
def test_a_second_run_on_a_running_runs_folder_is_refused_at_once(tmp_path):
    out = tmp_path / "run"
    proc = _holder(out)  # what a running example holds
    try:
        tic = time.perf_counter()
        second = run_example("preset=smoke", f"out_dir={out}")
        assert second.returncode != 0 and f"is in use by process {proc.pid}" in second.stderr
        assert time.perf_counter() - tic < 60 and not (out / "config.json").exists()  # refused before writing anything
    finally:
        proc.kill()
        proc.wait()
