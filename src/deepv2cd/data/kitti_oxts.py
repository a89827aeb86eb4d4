"""KITTI raw OXTS (GPS/IMU) packets and the poses they give.

Each ``oxts/data/%010d.txt`` holds one line of 30 values (the devkit's ``dataformat.txt``): lat, lon
(degrees), alt (m), roll, pitch, yaw (rad; yaw 0 = east, counter-clockwise), then velocities,
accelerations, angular rates, accuracies and five integer status fields.

The IMU pose follows the devkit's ``convertOxtsToPose``: a Mercator projection whose scale
``cos(lat0)`` comes from the drive's first frame gives east/north metres, the altitude gives up,
and the rotation is ``Rz(yaw) Ry(pitch) Rx(roll)``. ``T_w_imu`` maps IMU coordinates to that local
east-north-up world.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

EARTH_RADIUS = 6378137.0  # metres, the devkit's value

OXTS_FIELDS = (
    "lat", "lon", "alt", "roll", "pitch", "yaw", "vn", "ve", "vf", "vl", "vu", "ax", "ay", "az", "af", "al", "au",
    "wx", "wy", "wz", "wf", "wl", "wu", "pos_accuracy", "vel_accuracy", "navstat", "numsats", "posmode",
    "velmode", "orimode",
)


def read_oxts(path: str | os.PathLike) -> np.ndarray:
    """The 30 values of one OXTS file as a float64 array.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: not 30 numbers, naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: OXTS file not found")
    text = path.read_text(encoding="utf-8", errors="replace").split()
    try:
        values = np.array([float(v) for v in text], dtype=np.float64)
    except ValueError as exc:
        raise ValueError(f"{path}: OXTS values must be numbers ({exc})") from exc
    if values.size != len(OXTS_FIELDS):
        raise ValueError(f"{path}: expected {len(OXTS_FIELDS)} OXTS values, found {values.size}")
    return values


def mercator_scale(lat0: float) -> float:
    """The devkit's Mercator scale ``cos(lat0)`` from the first frame's latitude (degrees)."""
    return float(np.cos(np.deg2rad(lat0)))


def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def imu_pose(packet: np.ndarray, scale: float) -> np.ndarray:
    """``[4, 4]`` ``T_w_imu`` (IMU -> east-north-up world, metres) of one OXTS packet.

    Args:
        packet: the 30 OXTS values (only lat, lon, alt, roll, pitch, yaw are used).
        scale: :func:`mercator_scale` of the drive's first frame.

    Example:
        >>> p = np.zeros(30); p[0] = 49.0
        >>> imu_pose(p, mercator_scale(49.0))[:3, 3].round(1)   # doctest: +SKIP
        array([      0. , 5948635.3,       0. ])
    """
    lat, lon, alt, roll, pitch, yaw = packet[:6]
    tx = scale * np.deg2rad(lon) * EARTH_RADIUS
    ty = scale * EARTH_RADIUS * np.log(np.tan(np.deg2rad(90.0 + lat) / 2.0))
    T = np.eye(4)
    T[:3, :3] = _rot(2, yaw) @ _rot(1, pitch) @ _rot(0, roll)
    T[:3, 3] = (tx, ty, alt)
    return T


def drive_scale(oxts_dir: str | os.PathLike) -> float:
    """The Mercator scale of a drive, from its first OXTS file (``%010d.txt`` sorted by name)."""
    oxts_dir = Path(oxts_dir)
    files = sorted(oxts_dir.glob("*.txt"))
    if not files:
        raise FileNotFoundError(f"{oxts_dir}: no OXTS files")
    return mercator_scale(read_oxts(files[0])[0])
