import json
from pathlib import Path

import pytest

from tests._scripts import load_script


def _bench():
    return load_script("bench/learning.py")


def _run(folder: Path, rates: list[float], iterations: list[int]) -> Path:
    folder.mkdir()
    history = [{"iteration": i, "frames": 1000 * (i + 1), "wall_time": 60.0 * (k + 1), "success_rate": r} for k, (i, r) in enumerate(zip(iterations, rates))]
    (folder / "history.json").write_text(json.dumps(history))
    return folder


def test_print_lines_up_runs_by_iteration_with_mean_and_std(tmp_path, capsys):
    a = _run(tmp_path / "seed0", [0.0, 0.4, 0.2], [0, 1500, 3000])
    b = _run(tmp_path / "seed1", [0.0, 0.2, 0.4], [0, 1500, 2900])  # its budget ended at 2900
    _bench().main(["--print", str(a), str(b), "--plot", str(tmp_path / "curves.png")])
    lines = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: line for line in lines if line.split()[0].isdigit()}
    assert rows["1500"].endswith("30 +- 10") and "40 (  2.0)" in rows["1500"]
    assert "-" in rows["2900"].split()[1] and rows["3000"].endswith("20 +- 0")
    assert "best: 40 / 40 %, mean 40 +- 0 %" in lines and "final: 20 / 40 %, mean 30 +- 10 %" in lines
    assert (tmp_path / "curves.png").stat().st_size > 1000


def test_print_names_a_folder_without_history(tmp_path):
    with pytest.raises(SystemExit, match="no history.json in"):
        _bench().main(["--print", str(tmp_path)])
