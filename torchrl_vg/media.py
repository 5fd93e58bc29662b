"""Writing rollouts and frames as videos and images people can look at."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch


def _to_hwc(frames: torch.Tensor | np.ndarray) -> np.ndarray:
    array = frames.detach().cpu().numpy() if isinstance(frames, torch.Tensor) else np.asarray(frames)
    if array.dtype != np.uint8 or array.ndim < 3 or array.shape[-3] != 3:
        raise ValueError(f"frames must be uint8 [..., 3, H, W], got {array.dtype} {array.shape}")
    return np.moveaxis(array, -3, -1)


def write_video(frames: torch.Tensor | np.ndarray, path: str | Path, *, fps: int = 20) -> Path:
    """Writes uint8 ``[T, 3, H, W]`` frames as an mp4 (or gif, by the file suffix).

    Examples:
        >>> import tempfile, torch
        >>> with tempfile.TemporaryDirectory() as d:
        ...     write_video(torch.zeros(4, 3, 16, 16, dtype=torch.uint8), f"{d}/a.mp4").stat().st_size > 0
        True
    """
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    hwc = _to_hwc(frames)
    if hwc.ndim != 4:
        raise ValueError(f"frames must be [T, 3, H, W], got {tuple(hwc.shape)} (channels last shown)")
    if path.suffix == ".gif":
        imageio.mimsave(path, list(hwc), duration=1 / fps, loop=0)
    else:
        # 16-pixel macro blocks: pad frames so that ffmpeg need not resize them.
        pad_h, pad_w = (-hwc.shape[1]) % 16, (-hwc.shape[2]) % 16
        if pad_h or pad_w:
            hwc = np.pad(hwc, ((0, 0), (0, pad_h), (0, pad_w), (0, 0)))
        with imageio.get_writer(path, fps=fps, codec="libx264", quality=8, macro_block_size=16) as writer:
            for frame in hwc:
                writer.append_data(frame)
    return path


def save_image_grid(rows: Sequence[torch.Tensor], path: str | Path, *, scale: int = 1) -> Path:
    """Saves rows of uint8 ``[N, 3, H, W]`` frames as one PNG grid (rows may differ in length).

    Examples:
        >>> import tempfile, torch
        >>> with tempfile.TemporaryDirectory() as d:
        ...     p = save_image_grid([torch.zeros(3, 3, 8, 8, dtype=torch.uint8)], f"{d}/g.png", scale=2)
        ...     __import__("PIL.Image").Image.open(p).size
        (48, 16)
    """
    from PIL import Image

    rows = [_to_hwc(r) for r in rows]
    height, width = rows[0].shape[1:3]
    columns = max(r.shape[0] for r in rows)
    grid = np.full((len(rows) * height, columns * width, 3), 255, np.uint8)
    for i, row in enumerate(rows):
        if row.shape[1:3] != (height, width):
            raise ValueError(f"row {i} has frames of {row.shape[1:3]}, expected {(height, width)}")
        for j, frame in enumerate(row):
            grid[i * height : (i + 1) * height, j * width : (j + 1) * width] = frame
    image = Image.fromarray(grid)
    if scale != 1:
        image = image.resize((image.width * scale, image.height * scale), Image.NEAREST)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    image.save(path)
    return path
