"""Running the networks faster: mixed precision and ``torch.compile``.

Mixed precision: weights, optimiser states and the losses stay float32; only the matmuls and
convolutions inside ``torch.autocast`` run in bfloat16. On CPUs with AMX or AVX512-BF16 (these
machines: Sapphire Rapids) oneDNN runs them about twice as fast (``bench/video_speed.py --train``
measures it side by side); on CPUs without, bfloat16 is emulated and slower, which is why
``"auto"`` checks.

Compilation: ``torch.compile`` fuses the elementwise work around the convolutions (GroupNorm, SiLU,
the bfloat16 casts: 40 % of an eager CPU train step of the video model). It needs a C++ compiler on
a CPU and takes minutes the first time (cached for later runs), so it pays for long runs only.
"""

from __future__ import annotations

import contextlib
import logging
import shutil

import torch

logger = logging.getLogger(__name__)

PRECISIONS = ("auto", "bf16", "fp16", "fp32")


def cpu_has_fast_bf16() -> bool:
    """Whether this CPU runs bfloat16 matmuls in hardware (AMX tiles or AVX512-BF16).

    Examples:
        >>> isinstance(cpu_has_fast_bf16(), bool)
        True
    """
    return bool(torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported())


def resolve_autocast_dtype(precision: str, device: torch.device | str = "cpu") -> torch.dtype | None:
    """The autocast dtype for ``precision`` on ``device``: ``torch.bfloat16``, ``torch.float16`` or ``None`` (float32).

    ``"auto"`` is bfloat16 on a CUDA device that supports it, float16 on one that does not (older GPUs;
    the updates then scale the loss, :func:`grad_scaler`), bfloat16 on a CPU with hardware bfloat16 and
    float32 on other CPUs; ``"bf16"`` and ``"fp16"`` force theirs; ``"fp32"`` turns autocast off.

    Raises:
        ValueError: an unknown ``precision``.

    Examples:
        >>> resolve_autocast_dtype("fp32") is None
        True
        >>> resolve_autocast_dtype("bf16")
        torch.bfloat16
        >>> resolve_autocast_dtype("half")
        Traceback (most recent call last):
        ...
        ValueError: precision='half' is unknown; use one of ('auto', 'bf16', 'fp16', 'fp32')
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision={precision!r} is unknown; use one of {PRECISIONS}")
    if precision == "fp32":
        return None
    if precision == "bf16":
        return torch.bfloat16
    if precision == "fp16":
        return torch.float16
    device = torch.device(device)
    if device.type == "cuda":
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    return torch.bfloat16 if device.type == "cpu" and cpu_has_fast_bf16() else None


def autocast(device: torch.device | str, dtype: torch.dtype | None) -> contextlib.AbstractContextManager:
    """``torch.autocast`` on ``device``'s type in ``dtype``, or a no-op context when ``dtype`` is None.

    Examples:
        >>> import torch
        >>> with autocast("cpu", torch.bfloat16):
        ...     (torch.ones(2, 2) @ torch.ones(2, 2)).dtype
        torch.bfloat16
        >>> with autocast("cpu", None):
        ...     (torch.ones(2, 2) @ torch.ones(2, 2)).dtype
        torch.float32
    """
    if dtype is None:
        return contextlib.nullcontext()
    return torch.autocast(torch.device(device).type, dtype=dtype)


def grad_scaler(device: torch.device | str, dtype: torch.dtype | None) -> torch.amp.GradScaler:
    """Loss scaling for float16 autocast: an enabled ``torch.amp.GradScaler`` when ``dtype``
    is float16, a disabled one otherwise (its ``scale``, ``unscale_``, ``step`` and ``update`` then leave
    the loss, the gradients and the optimiser step exactly as without it).

    Examples:
        >>> import torch
        >>> grad_scaler("cpu", torch.float16).is_enabled(), grad_scaler("cpu", torch.bfloat16).is_enabled()
        (True, False)
        >>> model = torch.nn.Linear(2, 1)
        >>> opt = torch.optim.SGD(model.parameters(), lr=0.1)
        >>> scaler = grad_scaler("cpu", None)
        >>> scaler.scale(model(torch.ones(1, 2)).sum()).backward()
        >>> scaler.unscale_(opt)
        >>> scaler.step(opt)
        >>> scaler.update()
        >>> scaler.state_dict()  # nothing to checkpoint when disabled
        {}
    """
    return torch.amp.GradScaler(torch.device(device).type, enabled=dtype is torch.float16)


def resolve_compile(option: bool | str, device: torch.device | str = "cpu") -> bool:
    """Whether to ``torch.compile``: ``True``/``False`` as given; ``"auto"`` compiles on CUDA, and on a
    CPU when a C++ compiler is on the PATH (inductor's CPU backend needs one; a line says when not).

    Raises:
        ValueError: an option other than True, False or "auto".

    Examples:
        >>> resolve_compile(False), resolve_compile(True)
        (False, True)
        >>> resolve_compile("yes")
        Traceback (most recent call last):
        ...
        ValueError: compile='yes' must be true, false or 'auto'
    """
    if isinstance(option, bool):
        return option
    if option != "auto":
        raise ValueError(f"compile={option!r} must be true, false or 'auto'")
    if torch.device(device).type == "cuda":
        return True
    found = any(shutil.which(c) for c in ("c++", "g++", "clang++"))
    if not found:
        logger.info("compile=auto: no C++ compiler on the PATH, so running eagerly (apt-get install g++ to compile)")
    return found


def compile_networks(module: torch.nn.Module, **compile_kwargs) -> list[str]:
    """``torch.compile`` in place each child of ``module`` that has trainable weights (an actor's encoders and
    its UNet or MLP), for the training updates. Returns their names.

    In place (``nn.Module.compile``), so the state dict keeps its names and checkpoints load either way; the
    module's own forward, and any copy taken before (the EMA policy that acts in envs at batch 1, whose
    shapes change from call to call), stay eager. Each child compiles lazily, at its first call.
    ``compile_kwargs`` go to ``torch.compile`` (``backend=``, ``mode=``). Written by hand: TorchRL's own
    scripts compile a whole update function, which here would also trace the goal augmentation's random
    draws and the scheduler's noising; the networks are where the time goes.

    Examples:
        >>> import torch
        >>> net = torch.nn.Sequential(torch.nn.Linear(2, 3), torch.nn.ReLU(), torch.nn.Linear(3, 1))
        >>> compile_networks(net, backend="eager")  # children with weights only
        ['0', '2']
        >>> list(net.state_dict())  # the names checkpoints use are unchanged
        ['0.weight', '0.bias', '2.weight', '2.bias']
        >>> net(torch.ones(4, 2)).shape
        torch.Size([4, 1])
    """
    names = []
    for name, child in module.named_children():
        if any(p.requires_grad for p in child.parameters()):
            child.compile(**compile_kwargs)
            names.append(name)
    return names


def resolve_device(option: str) -> torch.device:
    """The device of a ``run.device`` option: ``"auto"`` is CUDA when torch sees one, else the CPU; a CUDA
    device asked for on a machine without one is refused in one line.

    Examples:
        >>> resolve_device("cpu")
        device(type='cpu')
        >>> resolve_device("auto").type in ("cpu", "cuda")
        True
    """
    device = torch.device(("cuda" if torch.cuda.is_available() else "cpu") if option == "auto" else option)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device={option} but torch sees no CUDA device here: use device=cpu (or auto)")
    return device
