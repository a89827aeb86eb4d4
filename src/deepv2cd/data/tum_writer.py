"""Write frames, depth and poses as a TUM RGB-D sequence (the layout :class:`~deepv2cd.data.TUMRGBD` reads).

What ``deepv2cd synth`` writes for indoor data and what a user converts a recording to: ``rgb/`` and
``depth/`` PNGs named by time stamp, ``rgb.txt``, ``depth.txt``, ``groundtruth.txt``
(``timestamp tx ty tz qx qy qz qw``, camera-to-world) and ``intrinsics.txt`` (fx fy cx cy). Depth
is stored as TUM stores it, ``round(5000 z)`` in 16 bits: depths beyond 65535 / 5000 = 13.1 m (and
0, no depth) are written as 0.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from ..io.poses import save_poses_tum
from ..utils.atomic import atomic_directory, atomic_write_text
from .tum import DEPTH_SCALE

MAX_TUM_DEPTH = 65535 / DEPTH_SCALE


def _array(x) -> np.ndarray:
    return x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


def write_tum_sequence(folder: str | os.PathLike, images, depth, poses, intrinsics, fps: float = 30.0,
                       start_time: float = 0.0, overwrite: bool = False) -> Path:
    """Write N frames as a TUM RGB-D sequence folder; it appears only when complete.

    Args:
        folder: the sequence folder to create.
        images: ``[N, 3, H, W]`` (or ``[N, H, W, 3]``) in [0, 255].
        depth: ``[N, H, W]`` metres, 0 = none.
        poses: ``[N, 4, 4]`` world-to-camera.
        intrinsics: ``[fx, fy, cx, cy]`` of the images.
        fps: frame rate of the time stamps (TUM: 30 Hz).
        start_time: the first time stamp (seconds).

    Example:
        >>> write_tum_sequence("room_000", clip.images, depth, clip.poses, clip.intrinsics)  # doctest: +SKIP
    """
    images, depth, poses = _array(images), _array(depth), _array(poses)
    if images.ndim != 4 or 3 not in (images.shape[1], images.shape[-1]):
        raise ValueError(f"images: expected [N, 3, H, W] or [N, H, W, 3], got {list(images.shape)}")
    if images.shape[1] == 3 and images.shape[-1] != 3:
        images = images.transpose(0, 2, 3, 1)
    n, h, w = images.shape[:3]
    if depth.shape != (n, h, w):
        raise ValueError(f"depth: expected [{n}, {h}, {w}] to match the images, got {list(depth.shape)}")
    if poses.shape != (n, 4, 4):
        raise ValueError(f"poses: expected [{n}, 4, 4], got {list(poses.shape)}")
    K = np.asarray(_array(intrinsics), dtype=np.float64).reshape(-1)
    if K.size != 4:
        raise ValueError(f"intrinsics: expected fx, fy, cx, cy, got {K.size} values")
    times = start_time + np.arange(n) / float(fps)
    with atomic_directory(folder, overwrite=overwrite) as tmp:
        (tmp / "rgb").mkdir()
        (tmp / "depth").mkdir()
        rgb_lines = ["# color images", "# timestamp filename"]
        depth_lines = ["# depth maps", "# timestamp filename"]
        for t, image, z in zip(times, images, depth):
            name = f"{t:.6f}.png"
            Image.fromarray(np.clip(np.rint(image), 0, 255).astype(np.uint8)).save(tmp / "rgb" / name)
            raw = np.rint(np.where((z > 0) & (z <= MAX_TUM_DEPTH), z, 0.0) * DEPTH_SCALE).astype(np.uint16)
            Image.fromarray(raw).save(tmp / "depth" / name)
            rgb_lines.append(f"{t:.6f} rgb/{name}")
            depth_lines.append(f"{t:.6f} depth/{name}")
        atomic_write_text(tmp / "rgb.txt", "\n".join(rgb_lines) + "\n")
        atomic_write_text(tmp / "depth.txt", "\n".join(depth_lines) + "\n")
        save_poses_tum(tmp / "groundtruth.txt", poses, timestamps=times)
        atomic_write_text(tmp / "intrinsics.txt", " ".join(f"{v:.6f}" for v in K) + "\n")
    return Path(folder)
