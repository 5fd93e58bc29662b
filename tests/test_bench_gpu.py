import json

import pytest
import torch

from tests._scripts import load_script


def test_gpu_bench_runs_to_the_end_in_its_smoke_form(tmp_path, capsys):
    out = tmp_path / "gpu.json"
    result = load_script("bench/gpu.py").main(["--smoke", "--repeats", "1", "--out", str(out)])
    saved = json.loads(out.read_text())
    assert saved["smoke"] is True and saved == json.loads(json.dumps(result))
    hours = saved["projection"]["gpu_hours"]
    assert hours["total"] > 0 and abs(hours["total"] - sum(v for k, v in hours.items() if k != "total")) < 1e-9
    assert saved["policy"]["update_s_fp32"] > 0 and saved["video"]["plan10_batch8_s"] > 0
    printed = capsys.readouterr().out
    assert "a paper run" in printed and ("no CUDA device here" in printed) != torch.cuda.is_available()


@pytest.mark.skipif(torch.cuda.is_available(), reason="on a GPU machine the full run is the bench itself, not a test")
def test_without_cuda_it_says_so_and_measures_nothing(tmp_path, capsys):
    assert load_script("bench/gpu.py").main(["--out", str(tmp_path / "gpu.json")]) is None
    assert "no CUDA device here" in capsys.readouterr().out and not (tmp_path / "gpu.json").exists()
