"""Coloured point clouds of the keyframe depth, as PLY files.

Each kept pixel ``(u, v)`` with depth ``Z`` becomes the vertex ``pi_inv((u, v), Z)`` in the
keyframe's camera coordinates (x right, y down, z forward, metres), coloured by the keyframe image.
``keep`` keeps only the given percentage of the most certain pixels: lowest learned sigma, or
lowest entropy when the model has no uncertainty head.
"""

from __future__ import annotations

import os

import numpy as np
import torch

from ..geometry import backproject
from ..utils.atomic import atomic_path


def _np(values) -> np.ndarray:
    if hasattr(values, "detach"):
        values = values.detach().cpu().numpy()
    return np.asarray(values)


def keep_mask(valid, uncertainty=None, keep: float = 100.0) -> np.ndarray:
    """``[H, W]`` bool: the ``keep`` % of the ``valid`` pixels with the lowest ``uncertainty``.

    The count kept is ``round(keep / 100 * valid.sum())``; ties are broken by pixel order.

    Example:
        >>> keep_mask(np.ones((1, 4), bool), np.array([[3.0, 1.0, 2.0, 0.5]]), keep=50).tolist()
        [[False, True, False, True]]
    """
    valid = _np(valid).astype(bool)
    if not 0.0 <= float(keep) <= 100.0:
        raise ValueError(f"keep: expected a percentage in [0, 100], got {keep}")
    if keep >= 100.0 or uncertainty is None:
        return valid.copy()
    u = _np(uncertainty).astype(np.float64)
    if u.shape != valid.shape:
        raise ValueError(f"uncertainty: expected shape {list(valid.shape)}, got {list(u.shape)}")
    flat = np.flatnonzero(valid.ravel())
    count = int(round(keep / 100.0 * flat.size))
    order = np.argsort(np.nan_to_num(u.ravel()[flat], nan=np.inf), kind="stable")
    out = np.zeros(valid.size, dtype=bool)
    out[flat[order[:count]]] = True
    return out.reshape(valid.shape)


def point_cloud(depth, image, intrinsics, uncertainty=None, keep: float = 100.0):
    """Vertices and colours of the keyframe's kept pixels.

    Args:
        depth: ``[H, W]`` metres (pixels with non-positive or non-finite depth are never kept).
        image: ``[3, H, W]`` or ``[H, W, 3]``, 0-255.
        intrinsics: ``[4]``.
        uncertainty: ``[H, W]`` (sigma or entropy; lower is more certain) or None.
        keep: percentage of the valid pixels to keep.

    Returns:
        ``(points [M, 3] float32, colors [M, 3] uint8, mask [H, W] bool)``, vertices in row-major
        pixel order.
    """
    d = torch.as_tensor(_np(depth), dtype=torch.float32)
    if d.dim() != 2:
        raise ValueError(f"depth: expected [H, W], got shape {list(d.shape)}")
    img = _np(image)
    if img.ndim == 3 and img.shape[0] == 3 and img.shape[-1] != 3:
        img = np.moveaxis(img, 0, -1)
    if img.shape != (*d.shape, 3):
        raise ValueError(f"image: expected [3, H, W] or [H, W, 3] with (H, W) = {tuple(d.shape)}, "
                         f"got {list(_np(image).shape)}")
    valid = torch.isfinite(d) & (d > 0)
    mask = keep_mask(valid.numpy(), uncertainty, keep)
    K = torch.as_tensor(_np(intrinsics), dtype=torch.float32).reshape(1, 4)
    xyz = backproject(torch.where(valid, d, torch.zeros_like(d))[None], K)[0].numpy()
    colors = np.clip(np.rint(img.astype(np.float64)), 0, 255).astype(np.uint8)
    return xyz[mask].astype(np.float32), colors[mask], mask


def save_ply(path: str | os.PathLike, points, colors=None, binary: bool = True) -> None:
    """Write a PLY point cloud (binary little endian or ASCII; atomic write).

    Vertices have ``float x, y, z`` and, with ``colors``, ``uchar red, green, blue``.

    Args:
        points: ``[M, 3]``.
        colors: ``[M, 3]`` uint8 or None.
        binary: binary little endian (compact, what viewers read fastest) or ASCII.
    """
    pts = _np(points).astype("<f4", copy=False)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points: expected [M, 3], got shape {list(pts.shape)}")
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        col = _np(colors)
        if col.shape != pts.shape:
            raise ValueError(f"colors: expected shape {list(pts.shape)}, got {list(col.shape)}")
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vertex = np.empty(pts.shape[0], dtype=fields)
    vertex["x"], vertex["y"], vertex["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    if colors is not None:
        col = np.clip(col, 0, 255).astype(np.uint8)
        vertex["red"], vertex["green"], vertex["blue"] = col[:, 0], col[:, 1], col[:, 2]
    props = "".join(f"property {'float' if t == '<f4' else 'uchar'} {n}\n" for n, t in fields)
    header = (f"ply\nformat {'binary_little_endian' if binary else 'ascii'} 1.0\n"
              f"comment deepv2cd keyframe point cloud, camera coordinates (x right, y down, z forward), metres\n"
              f"element vertex {pts.shape[0]}\n{props}end_header\n")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(header.encode("ascii"))
            if binary:
                f.write(vertex.tobytes())
            else:
                fmt = " ".join("%.7g" if t == "<f4" else "%d" for _, t in fields)
                rows = np.column_stack([vertex[n].astype(np.float64) for n, _ in fields]) if len(vertex) else []
                if len(vertex):
                    np.savetxt(f, rows, fmt=fmt)


def read_ply(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a vertex-only PLY as written by :func:`save_ply`: ``{"x": ..., "red": ..., ...}``."""
    types = {"float": "<f4", "float32": "<f4", "double": "<f8", "uchar": "u1", "uint8": "u1",
             "int": "<i4", "int32": "<i4"}
    with open(path, "rb") as f:
        if f.readline().strip() != b"ply":
            raise ValueError(f"{path}: not a PLY file")
        fmt, count, fields = None, 0, []
        while True:
            line = f.readline()
            if not line:
                raise ValueError(f"{path}: PLY header has no end_header")
            words = line.decode("ascii", errors="replace").split()
            if not words:
                continue
            if words[0] == "format":
                fmt = words[1]
            elif words[:2] == ["element", "vertex"]:
                count = int(words[2])
            elif words[0] == "property":
                fields.append((words[2], types[words[1]]))
            elif words[0] == "end_header":
                break
        if fmt == "binary_little_endian":
            data = np.frombuffer(f.read(), dtype=fields, count=count)
        elif fmt == "ascii":
            rows = np.loadtxt(f, ndmin=2) if count else np.zeros((0, len(fields)))
            data = np.empty(count, dtype=fields)
            for i, (name, _) in enumerate(fields):
                data[name] = rows[:, i]
        else:
            raise ValueError(f"{path}: unsupported PLY format {fmt!r}")
    return {name: np.array(data[name]) for name, _ in fields}
