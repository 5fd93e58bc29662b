import pytest
import torch

from torchrl_vg.acceleration import autocast, cpu_has_fast_bf16, grad_scaler, resolve_autocast_dtype, resolve_compile


def test_precision_names_resolve_to_an_autocast_dtype():
    assert resolve_autocast_dtype("fp32") is None
    assert resolve_autocast_dtype("bf16") is torch.bfloat16
    assert resolve_autocast_dtype("auto", "cpu") is (torch.bfloat16 if cpu_has_fast_bf16() else None)
    assert resolve_autocast_dtype("fp16") is torch.float16
    with pytest.raises(ValueError, match="precision='half' is unknown; use one of"):
        resolve_autocast_dtype("half")


@pytest.mark.parametrize("has_bf16, expected", [(True, torch.bfloat16), (False, torch.float16)])
def test_auto_on_a_gpu_is_bf16_or_fp16_with_a_loss_scaler(monkeypatch, has_bf16, expected):
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: has_bf16)
    dtype = resolve_autocast_dtype("auto", "cuda")
    assert dtype is expected
    assert grad_scaler("cpu", dtype).is_enabled() is (expected is torch.float16)


def test_an_enabled_scaler_skips_an_overflowing_step_and_backs_off():
    model = torch.nn.Linear(2, 1)
    opt = torch.optim.SGD(model.parameters(), lr=0.1)
    scaler = grad_scaler("cpu", torch.float16)
    before = [p.detach().clone() for p in model.parameters()]
    scale = scaler.get_scale()
    loss = model(torch.ones(1, 2)).sum() * float("inf")  # an overflow, as float16 gradients can
    scaler.scale(loss).backward()
    scaler.step(opt)
    scaler.update()
    assert all(torch.equal(a, p) for a, p in zip(before, model.parameters())) and scaler.get_scale() == scale / 2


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
