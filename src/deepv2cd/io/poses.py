"""Camera trajectories on disk: KITTI odometry and TUM RGB-D formats.

Both files store **camera-to-world** poses (the inverse of the world-to-camera ``g`` used
everywhere else in deepv2cd), one frame a line, in time order:

- **KITTI odometry**: 12 numbers, the first three rows of the 4x4 camera-to-world matrix in
  row-major order ``r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz``: it takes a point from the
  frame's camera coordinates into world coordinates. In KITTI's own files the world is the first
  frame's camera; the readers and writers here take whatever world the poses are in.
- **TUM**: ``timestamp tx ty tz qx qy qz qw``: the camera centre in world coordinates and the
  camera-to-world rotation as a unit quaternion (Hamilton, scalar last, ``qw >= 0``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
import torch

from ..geometry import se3_inverse
from ..utils.atomic import atomic_write_text


def _np_poses(poses) -> np.ndarray:
    if hasattr(poses, "detach"):
        poses = poses.detach().cpu().numpy()
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise ValueError(f"poses: expected [N, 4, 4], got shape {list(arr.shape)}")
    if not np.isfinite(arr).all():
        raise ValueError("poses: not finite")
    return arr


def rigid_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of ``[..., 4, 4]`` rigid transforms: ``[R^T, -R^T t]``."""
    R, t = T[..., :3, :3], T[..., :3, 3:]
    out = np.zeros_like(T)
    out[..., :3, :3] = np.swapaxes(R, -1, -2)
    out[..., :3, 3:] = -np.swapaxes(R, -1, -2) @ t
    out[..., 3, 3] = 1.0
    return out


def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """``[..., 3, 3]`` rotation matrices -> ``[..., 4]`` unit quaternions ``(qx, qy, qz, qw)``, ``qw >= 0``.

    Shepperd's method: solve through the largest of ``1 + trace, 1 + 2 R_ii - trace`` to avoid the
    loss of precision near 180-degree rotations.

    Example:
        >>> rotation_to_quaternion(np.eye(3)).tolist()
        [0.0, 0.0, 0.0, 1.0]
    """
    R = np.asarray(R, dtype=np.float64)
    m = R.reshape(-1, 3, 3)
    q = np.empty((m.shape[0], 4))
    tr = np.trace(m, axis1=1, axis2=2)
    cand = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    best = np.argmax(cand, axis=1)
    for i, r in enumerate(m):
        if best[i] == 0:
            s = 2.0 * np.sqrt(max(1.0 + tr[i], 1e-300))
            q[i] = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
        elif best[i] == 1:
            s = 2.0 * np.sqrt(max(1.0 + r[0, 0] - r[1, 1] - r[2, 2], 1e-300))
            q[i] = [0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
        elif best[i] == 2:
            s = 2.0 * np.sqrt(max(1.0 - r[0, 0] + r[1, 1] - r[2, 2], 1e-300))
            q[i] = [(r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
        else:
            s = 2.0 * np.sqrt(max(1.0 - r[0, 0] - r[1, 1] + r[2, 2], 1e-300))
            q[i] = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1.0
    return q.reshape(*R.shape[:-2], 4)


def quaternion_to_rotation(q: np.ndarray) -> np.ndarray:
    """``[..., 4]`` quaternions ``(qx, qy, qz, qw)`` (normalised here) -> ``[..., 3, 3]`` rotations."""
    q = np.asarray(q, dtype=np.float64)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if (norm < 1e-12).any():
        raise ValueError("quaternion: zero-length quaternion")
    x, y, z, w = np.moveaxis(q / norm, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def save_poses_kitti(path: str | os.PathLike, poses) -> None:
    """Write world-to-camera poses ``[N, 4, 4]`` as a KITTI odometry file (camera-to-world, 12 numbers a line)."""
    c2w = rigid_inverse(_np_poses(poses))
    lines = [" ".join(f"{v:.9e}" for v in T[:3].reshape(-1)) for T in c2w]
    atomic_write_text(path, "\n".join(lines) + "\n")


def read_poses_kitti(path: str | os.PathLike) -> torch.Tensor:
    """Read a KITTI odometry pose file: world-to-camera poses ``[N, 4, 4]`` float64 (the file's inverse)."""
    rows = []
    for n, line in enumerate(open(path).read().splitlines(), 1):
        if not line.strip():
            continue
        values = line.split()
        if len(values) != 12:
            raise ValueError(f"{path}:{n}: expected 12 numbers per line (KITTI odometry), got {len(values)}")
        rows.append([float(v) for v in values])
    c2w = np.tile(np.eye(4), (len(rows), 1, 1))
    if rows:
        c2w[:, :3, :] = np.asarray(rows).reshape(-1, 3, 4)
    return torch.from_numpy(rigid_inverse(c2w))


def save_poses_tum(path: str | os.PathLike, poses, timestamps: Sequence[float] | None = None) -> None:
    """Write world-to-camera poses ``[N, 4, 4]`` as a TUM trajectory (``timestamp tx ty tz qx qy qz qw``).

    Args:
        timestamps: ``N`` seconds (default: the frame index).
    """
    c2w = rigid_inverse(_np_poses(poses))
    stamps = np.arange(len(c2w), dtype=np.float64) if timestamps is None else np.asarray(timestamps, float)
    if stamps.shape != (len(c2w),):
        raise ValueError(f"timestamps: expected {len(c2w)} values, got shape {list(stamps.shape)}")
    q = rotation_to_quaternion(c2w[:, :3, :3]).reshape(-1, 4)
    lines = ["# timestamp tx ty tz qx qy qz qw (camera-to-world)"]
    for s, T, qi in zip(stamps, c2w, q):
        lines.append(" ".join([f"{s:.6f}"] + [f"{v:.9e}" for v in (*T[:3, 3], *qi)]))
    atomic_write_text(path, "\n".join(lines) + "\n")


def read_poses_tum(path: str | os.PathLike) -> tuple[np.ndarray, torch.Tensor]:
    """Read a TUM trajectory: ``(timestamps [N], world-to-camera poses [N, 4, 4] float64)``."""
    stamps, c2w = [], []
    for n, line in enumerate(open(path).read().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        values = line.split()
        if len(values) != 8:
            raise ValueError(f"{path}:{n}: expected 8 numbers per line (TUM), got {len(values)}")
        v = [float(x) for x in values]
        T = np.eye(4)
        T[:3, :3] = quaternion_to_rotation(np.asarray(v[4:8]))
        T[:3, 3] = v[1:4]
        stamps.append(v[0])
        c2w.append(T)
    c2w_arr = np.asarray(c2w).reshape(-1, 4, 4)
    return np.asarray(stamps), torch.from_numpy(rigid_inverse(c2w_arr))


def camera_motion(poses: torch.Tensor, keyframe: int) -> list[dict[str, float]]:
    """Each neighbour's motion relative to the keyframe: where its camera centre lies, how it turned.

    Args:
        poses: ``[n, 4, 4]`` world-to-camera; keyframe: the keyframe's position.

    Returns:
        Per neighbour (time order): ``frame`` (position), ``distance`` (metres), ``axial`` = |c_z| / |c|
        for the camera centre ``c`` in the keyframe's coordinates (1: straight along the optical
        axis), and ``rotation_deg``.
    """
    g = poses.double()
    rel = g @ se3_inverse(g[keyframe])[None]
    out = []
    for j in range(g.shape[0]):
        if j == keyframe:
            continue
        R, t = rel[j, :3, :3], rel[j, :3, 3]
        c = -R.T @ t
        dist = float(c.norm())
        cos = float(((torch.trace(R) - 1) / 2).clamp(-1, 1))
        out.append({"frame": j, "distance": dist, "axial": float(c[2].abs()) / dist if dist > 0 else 0.0,
                    "rotation_deg": float(torch.rad2deg(torch.arccos(torch.tensor(cos))))})
    return out
