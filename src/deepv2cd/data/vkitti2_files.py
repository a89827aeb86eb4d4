"""Virtual KITTI 2's files: the text tables (intrinsics, extrinsics, boxes) and the image formats.

Each reader checks its file's header and reports a malformed row by file and line; the image readers
return numpy arrays in the data set's own units (depth PNG: centimetres, 65535 = sky).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

INTRINSIC_HEADER = "frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]"
EXTRINSIC_HEADER = "frame cameraID r1,1 r1,2 r1,3 t1 r2,1 r2,2 r2,3 t2 r3,1 r3,2 r3,3 t3 0 0 0 1"
BBOX_HEADER = "frame cameraID trackID left right top bottom number_pixels truncation_ratio occupancy_ratio isMoving"
INFO_HEADER = "trackID label model color"
COLORS_HEADER = "Category r g b"
SKY_CM = 65535  # depth PNG value of sky
STEREO_BASELINE = 0.532725  # metres between Camera_0 and Camera_1
LIDAR_SCALE = 256.0  # KITTI-style depth PNGs: metres * 256


# --- text files -----------------------------------------------------------------------------------


def _read_table(path: Path, header: str, columns: int) -> list[list[str]]:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing")
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: unreadable ({exc})") from None
    if not lines or lines[0].split() != header.split():
        got = lines[0] if lines else "an empty file"
        raise ValueError(f"{path}: expected the header line {header!r}, got {got!r}")
    rows = []
    for n, line in enumerate(lines[1:], start=2):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != columns:
            raise ValueError(f"{path}, line {n}: expected {columns} columns, got {len(parts)}")
        rows.append(parts)
    return rows


def _read_camera_rows(path: Path, header: str, columns: int, camera: int) -> dict[int, np.ndarray]:
    """Rows ``frame cameraID v1 v2 ...`` of one camera: frame id -> the values (float64)."""
    out = {}
    for n, parts in enumerate(_read_table(path, header, columns), start=2):
        try:
            frame, cam = int(parts[0]), int(parts[1])
            values = np.array([float(v) for v in parts[2:]], np.float64)
        except ValueError:
            raise ValueError(f"{path}, row {n}: not a number") from None
        if cam == camera:
            out[frame] = values
    if not out:
        raise ValueError(f"{path}: no rows for camera {camera}")
    return out


def read_extrinsics(path: Path, camera: int = 0) -> dict[int, np.ndarray]:
    """``extrinsic.txt``: frame id -> ``[4, 4]`` world-to-camera (float64) of one camera."""
    return {f: v.reshape(4, 4) for f, v in _read_camera_rows(path, EXTRINSIC_HEADER, 18, camera).items()}


def read_intrinsics(path: Path, camera: int = 0) -> dict[int, np.ndarray]:
    """``intrinsic.txt``: frame id -> ``[fx, fy, cx, cy]`` (float64) of one camera."""
    return _read_camera_rows(path, INTRINSIC_HEADER, 6, camera)


def read_moving(path: Path, camera: int = 0) -> dict[int, set[int]]:
    """``bbox.txt``: frame id -> track ids with ``isMoving`` true."""
    out: dict[int, set[int]] = {}
    for n, parts in enumerate(_read_table(path, BBOX_HEADER, 11), start=2):
        try:
            frame, cam, track = int(parts[0]), int(parts[1]), int(parts[2])
        except ValueError:
            raise ValueError(f"{path}, row {n}: not a number") from None
        if cam == camera and parts[10].lower() == "true":
            out.setdefault(frame, set()).add(track)
    return out


# --- images ---------------------------------------------------------------------------------------


def _open(path: Path):
    from PIL import Image, UnidentifiedImageError

    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing")
    try:
        img = Image.open(path)
        img.load()
    except (OSError, UnidentifiedImageError, ValueError) as exc:
        raise OSError(f"{path}: unreadable image ({exc})") from None
    return img


def read_rgb(path: Path) -> np.ndarray:
    """``[H, W, 3]`` float32 in [0, 255]."""
    return np.asarray(_open(path).convert("RGB"), dtype=np.float32)


def read_depth(path: Path) -> np.ndarray:
    """Virtual KITTI 2 depth PNG -> ``[H, W]`` float32 metres, sky (65535) -> 0."""
    raw = np.asarray(_open(path))
    if raw.ndim != 2 or raw.dtype.kind not in "iu":
        raise OSError(f"{path}: expected a 16-bit single-channel depth PNG, got {raw.dtype} {list(raw.shape)}")
    raw = raw.astype(np.int64)
    return np.where(raw >= SKY_CM, 0.0, raw / 100.0).astype(np.float32)


def read_lidar(path: Path) -> np.ndarray:
    """KITTI-style sparse depth PNG (metres * 256, 0 = none) -> ``[H, W]`` float32 metres."""
    raw = np.asarray(_open(path))
    if raw.ndim != 2 or raw.dtype.kind not in "iu":
        raise OSError(f"{path}: expected a 16-bit single-channel depth PNG, got {raw.dtype} {list(raw.shape)}")
    return (raw.astype(np.float64) / LIDAR_SCALE).astype(np.float32)


def read_instances(path: Path) -> np.ndarray:
    """Instance PNG -> ``[H, W]`` int64 (trackID + 1, 0 = background)."""
    img = _open(path)
    arr = np.asarray(img if img.mode in ("P", "L", "I", "I;16") else img.convert("L"))
    return arr.astype(np.int64)


# --- resizing -------------------------------------------------------------------------------------


def resize_sparse(depth: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Resize a sparse depth map: every point moves to the pixel containing it, the nearest wins."""
    h0, w0 = depth.shape
    h1, w1 = size
    v, u = torch.nonzero(depth > 0, as_tuple=True)
    out = torch.full((h1 * w1,), float("inf"))
    if len(v):
        nv = ((v.double() + 0.5) * h1 / h0).floor().long().clamp(0, h1 - 1)
        nu = ((u.double() + 0.5) * w1 / w0).floor().long().clamp(0, w1 - 1)
        out.scatter_reduce_(0, nv * w1 + nu, depth[v, u], reduce="amin")
    out[torch.isinf(out)] = 0
    return out.reshape(h1, w1)


def cover(size: tuple[int, int], native: tuple[int, int]) -> tuple[tuple[int, int], int, int]:
    """How to bring a ``native`` (H0, W0) image to ``size`` (H, W) without distorting it.

    The image is scaled uniformly until it covers ``size``, then the surplus rows are cut from the
    top (sky, as the KITTI protocol crops) and the surplus columns evenly from both sides.

    Returns:
        ``((resized_h, resized_w), top, left)``.

    Example:
        >>> cover((192, 1088), (375, 1242))
        ((329, 1088), 137, 0)
    """
    (h, w), (h0, w0) = size, native
    scale = max(h / h0, w / w0)
    rh, rw = max(h, int(round(h0 * scale))), max(w, int(round(w0 * scale)))
    return (rh, rw), rh - h, (rw - w) // 2


def _resize_nearest(x: torch.Tensor, size) -> torch.Tensor:
    return F.interpolate(x[None, None].float(), size=size, mode="nearest-exact")[0, 0]
