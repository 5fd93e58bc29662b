import pytest
import torch

from torchrl_vg.acceleration import autocast, cpu_has_fast_bf16, resolve_autocast_dtype, resolve_compile


def test_precision_names_resolve_to_an_autocast_dtype():
    assert resolve_autocast_dtype("fp32") is None
    assert resolve_autocast_dtype("bf16") is torch.bfloat16
    assert resolve_autocast_dtype("auto", "cpu") is (torch.bfloat16 if cpu_has_fast_bf16() else None)
    with pytest.raises(ValueError, match="precision='fp16' is unknown; use one of"):
        resolve_autocast_dtype("fp16")


def test_autocast_runs_matmuls_in_the_dtype_and_is_a_no_op_without_one():
    x = torch.randn(4, 4)
    with autocast("cpu", torch.bfloat16):
        assert (x @ x).dtype is torch.bfloat16
    with autocast("cpu", None):
        assert (x @ x).dtype is torch.float32


def test_compile_option(monkeypatch):
    assert resolve_compile(True) and not resolve_compile(False)
    monkeypatch.setattr("shutil.which", lambda name: None)
    assert resolve_compile("auto", "cpu") is False  # no C++ compiler: eager, with a log line
    with pytest.raises(ValueError, match="compile='on' must be true, false or 'auto'"):
        resolve_compile("on")
