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

PRECISIONS = ("auto", "bf16", "fp32")


def cpu_has_fast_bf16() -> bool:
    """Whether this CPU runs bfloat16 matmuls in hardware (AMX tiles or AVX512-BF16).

    Examples:
        >>> isinstance(cpu_has_fast_bf16(), bool)
        True
    """
    return bool(torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported())


def resolve_autocast_dtype(precision: str, device: torch.device | str = "cpu") -> torch.dtype | None:
    """The autocast dtype for ``precision`` on ``device``: ``torch.bfloat16`` or ``None`` (float32).

    ``"auto"`` is bfloat16 on a CUDA device that supports it and on a CPU with hardware bfloat16,
    float32 elsewhere; ``"bf16"`` forces it; ``"fp32"`` turns it off.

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
        ValueError: precision='half' is unknown; use one of ('auto', 'bf16', 'fp32')
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision={precision!r} is unknown; use one of {PRECISIONS}")
    if precision == "fp32":
        return None
    if precision == "bf16":
        return torch.bfloat16
    device = torch.device(device)
    if device.type == "cuda":
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else None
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
