"""Velodyne scans of KITTI raw and the depth maps made from them.

A scan ``velodyne_points/data/%010d.bin`` is a flat float32 array of ``(x, y, z, reflectance)``
per point, in the velodyne frame (x forward, y left, z up, metres).

Two depth maps are made from a scan:

- :func:`velodyne_depth`: training supervision at the model's size. Each point is moved into the
  rectified camera, projected with the model image's intrinsics, rounded to the nearest pixel,
  and the nearest point wins a pixel; depth is the camera ``z``.
- :func:`velodyne_depth_protocol`: the evaluation ground truth of the Eigen split at native
  resolution, exactly as Monodepth2's ``export_gt_depth.py`` (and DeepV2D's evaluation script) make
  it: points with ``x >= 0``, the devkit projection ``P_rect R_rect T_velo``, pixel
  ``round(u) - 1, round(v) - 1`` (the devkit's MATLAB indexing), depth = the velodyne ``x``
  (``vel_depth=True``), nearest point per pixel.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .kitti_calib import KittiCalibration


def read_velodyne(path: str | os.PathLike) -> np.ndarray:
    """``[P, 4]`` float32 ``(x, y, z, reflectance)`` of one scan.

    Raises:
        FileNotFoundError: no such file. ValueError: a size that is not a multiple of 16 bytes.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: velodyne scan not found")
    data = np.fromfile(path, dtype=np.float32)
    if data.size % 4:
        raise ValueError(f"{path}: a velodyne scan holds 4 float32 per point, got {data.size} values")
    return data.reshape(-1, 4)


def _splat_min(rows: np.ndarray, cols: np.ndarray, depth: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A map holding, per pixel, the smallest depth of the points that land on it (0 elsewhere)."""
    out = np.full(shape, np.inf, dtype=np.float64)
    np.minimum.at(out, (rows, cols), depth)
    out[~np.isfinite(out)] = 0.0
    return out


def velodyne_depth(points: np.ndarray, T_cam_velo: np.ndarray, intrinsics: np.ndarray,
                   size: tuple[int, int]) -> np.ndarray:
    """Project a scan into an image of ``size``: ``[H, W]`` float32 depth (camera z, metres), 0 = no point.

    Args:
        points: ``[P, >=3]`` velodyne points.
        T_cam_velo: ``[4, 4]`` velodyne -> camera (``KittiCalibration.T_cam_velo``).
        intrinsics: ``[fx, fy, cx, cy]`` of the image (e.g. after resize and crop).
        size: ``(H, W)``.

    Example:
        >>> d = velodyne_depth(np.array([[10.0, 0, 0, 1]]), np.array(                  # doctest: +SKIP
        ...     [[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1.0]]), [100, 100, 50, 20], (40, 100))
        >>> d[20, 50]                                                                 # doctest: +SKIP
        10.0
    """
    H, W = size
    X = points[:, :3].astype(np.float64) @ T_cam_velo[:3, :3].T + T_cam_velo[:3, 3]
    z = X[:, 2]
    front = z > 1e-3
    X, z = X[front], z[front]
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    u = np.rint(fx * X[:, 0] / z + cx)
    v = np.rint(fy * X[:, 1] / z + cy)
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    return _splat_min(v[inside].astype(np.int64), u[inside].astype(np.int64), z[inside], (H, W)).astype(np.float32)


def velodyne_depth_protocol(points: np.ndarray, calib: KittiCalibration, size: tuple[int, int]) -> np.ndarray:
    """The Eigen-split evaluation ground truth at native resolution (Monodepth2's ``generate_depth_map``
    with ``vel_depth=True``): ``[h0, w0]`` float32, 0 = no point.

    Where several points share a pixel the nearest wins, per pixel (the published code's duplicate
    search also merges a pixel of the last column with the first pixel of the next row; those two
    columns lie outside the Garg crop that this ground truth is evaluated in).
    """
    h, w = size
    velo = points[points[:, 0] >= 0].astype(np.float64)
    homogeneous = np.concatenate([velo[:, :3], np.ones((len(velo), 1))], axis=1)
    image = homogeneous @ calib.P_velo_to_image.T
    u = np.round(image[:, 0] / image[:, 2]) - 1
    v = np.round(image[:, 1] / image[:, 2]) - 1
    depth = velo[:, 0]
    inside = (u >= 0) & (v >= 0) & (u < w) & (v < h)
    out = _splat_min(v[inside].astype(np.int64), u[inside].astype(np.int64), depth[inside], (h, w))
    out[out < 0] = 0.0
    return out.astype(np.float32)
