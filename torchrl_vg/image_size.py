"""Image sizes: an int (square) or an ``(H, W)`` pair, checked once for envs, policies and video models."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def as_image_size(image_size: int | Sequence[int]) -> tuple[int, int]:
    """Returns ``(H, W)`` from an int (square) or an ``(H, W)`` pair, with a clear error otherwise.

    Examples:
        >>> as_image_size(64)
        (64, 64)
        >>> as_image_size((96, 128))
        (96, 128)
    """
    if isinstance(image_size, (int, np.integer)) and not isinstance(image_size, bool):
        hw = (int(image_size), int(image_size))
    elif (
        isinstance(image_size, Sequence)
        and len(image_size) == 2
        and all(isinstance(v, (int, np.integer)) for v in image_size)
    ):
        hw = (int(image_size[0]), int(image_size[1]))
    else:
        raise ValueError(
            f"image_size={image_size!r} is not valid: pass an int (square) or an (H, W) pair of ints"
        )
    if min(hw) < 8 or max(hw) > 4096:
        raise ValueError(f"image_size={image_size!r} is out of range: each side must be in [8, 4096]")
    return hw
