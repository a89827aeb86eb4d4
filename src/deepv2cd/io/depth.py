"""Depth maps on disk: 16-bit PNG in millimetres, and float ``.npy`` arrays.

The PNG holds ``round(depth * 1000)`` as uint16: millimetre steps, 0 = no depth, saturating at
65.535 m (pixels beyond are written as 65535); a positive depth under 0.5 mm is written as 1 so that
0 keeps meaning "no depth". The ``.npy`` file keeps the full float32 value.
"""

from __future__ import annotations

import os

import numpy as np

from ..utils.atomic import atomic_path

MM_PER_M = 1000.0
PNG_MAX = 65535


def _to_numpy(values) -> np.ndarray:
    if hasattr(values, "detach"):
        values = values.detach().cpu().numpy()
    return np.asarray(values)


def depth_to_uint16(depth) -> np.ndarray:
    """``[H, W]`` metres -> uint16 millimetres (0 for non-finite or non-positive depth, saturating).

    Example:
        >>> depth_to_uint16(np.array([[1.2345, 0.0, 70.0, 1e-5]])).tolist()
        [[1234, 0, 65535, 1]]
    """
    d = _to_numpy(depth).astype(np.float64)
    if d.ndim != 2:
        raise ValueError(f"depth: expected a 2D map [H, W], got shape {list(d.shape)}")
    ok = np.isfinite(d) & (d > 0)
    mm = np.clip(np.rint(np.where(ok, d, 0.0) * MM_PER_M), 1, PNG_MAX)
    return np.where(ok, mm, 0).astype(np.uint16)


def save_depth_png(path: str | os.PathLike, depth) -> None:
    """Write ``[H, W]`` depth in metres as a 16-bit PNG in millimetres (atomic write)."""
    from PIL import Image

    mm = depth_to_uint16(depth)
    with atomic_path(path) as tmp:
        Image.fromarray(mm).save(tmp, format="PNG")


def read_depth_png(path: str | os.PathLike) -> np.ndarray:
    """Read a depth PNG written by :func:`save_depth_png`: ``[H, W]`` float32 metres, 0 = no depth."""
    from PIL import Image

    with Image.open(path) as im:
        arr = np.asarray(im)
    if arr.dtype != np.uint16:
        raise ValueError(f"{path}: expected a 16-bit depth PNG, got {arr.dtype} mode {im.mode}")
    return arr.astype(np.float32) / np.float32(MM_PER_M)


def save_npy(path: str | os.PathLike, values, dtype=np.float32) -> None:
    """Write an array (numpy or tensor) as ``.npy`` (atomic write)."""
    arr = _to_numpy(values).astype(dtype, copy=False)
    with atomic_path(path, suffix=".npy") as tmp:
        with open(tmp, "wb") as f:
            np.save(f, arr)
