"""KITTI calibration files: ``calib_cam_to_cam.txt``, ``calib_velo_to_cam.txt``, ``calib_imu_to_velo.txt``.

Each file holds lines ``key: v1 v2 ...`` (the KITTI raw devkit's format; ``calib_time`` is a date).
The frames chained here are those of the devkit:

- ``T_cam0_velo`` (``calib_velo_to_cam``: ``R``, ``T``): velodyne -> unrectified camera 0,
- ``R_rect_00``: camera 0 -> rectified camera 0,
- ``P_rect_0X`` = ``K [I | t]``: rectified camera 0 -> pixels of rectified camera X, so the
  rectified camera X frame is the rectified camera 0 frame shifted by ``t = K^-1 P[:, 3]``,
- ``T_velo_imu`` (``calib_imu_to_velo``: ``R``, ``T``): IMU/GPS (OXTS) -> velodyne.

The camera frame of this project's KITTI clips is the rectified camera X (X = 2, left colour), so
that its intrinsics are exactly ``P_rect_0X``'s and a point's depth is its ``z`` there.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np


def read_calib_file(path: str | os.PathLike, required: dict[str, int] | None = None) -> dict[str, np.ndarray]:
    """Read a KITTI calibration file into ``{key: float64 array}``; non-numeric values (dates) are skipped.

    Args:
        path: the file.
        required: ``{key: number of values}`` that must be present.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: a required key is missing or has the wrong number of values, naming the file.

    Example:
        >>> calib = read_calib_file("2011_09_26/calib_cam_to_cam.txt", {"P_rect_02": 12})   # doctest: +SKIP
        >>> calib["P_rect_02"].reshape(3, 4)[0, 0]                                         # doctest: +SKIP
        721.5377
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: calibration file not found")
    data: dict[str, np.ndarray] = {}
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            if ":" not in line:
                continue
            key, value = line.split(":", 1)
            try:
                data[key.strip()] = np.array([float(v) for v in value.split()], dtype=np.float64)
            except ValueError:
                continue  # calib_time and other text values
    for key, count in (required or {}).items():
        if key not in data:
            raise ValueError(f"{path}: missing key {key!r}")
        if data[key].size != count:
            raise ValueError(f"{path}: key {key!r} has {data[key].size} values, expected {count}")
    return data


def _rigid(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R.reshape(3, 3)
    T[:3, 3] = t.reshape(3)
    return T


def intrinsics_from_projection(P: np.ndarray) -> np.ndarray:
    """``[fx, fy, cx, cy]`` of a ``3 x 4`` rectified projection matrix ``P_rect``."""
    P = np.asarray(P, dtype=np.float64).reshape(3, 4)
    return np.array([P[0, 0], P[1, 1], P[0, 2], P[1, 2]])


def camera_offset(P: np.ndarray) -> np.ndarray:
    """``4 x 4`` transform rectified camera 0 -> rectified camera X for ``P_rect_0X = K [I | t]``."""
    P = np.asarray(P, dtype=np.float64).reshape(3, 4)
    T = np.eye(4)
    T[:3, 3] = np.linalg.solve(P[:, :3], P[:, 3])
    return T


@dataclass(frozen=True)
class KittiCalibration:
    """The calibration of one KITTI raw recording day, for one camera.

    Attributes:
        camera: 2 (left colour) or 3 (right colour).
        P_rect: ``[3, 4]`` ``P_rect_0X``.
        R_rect: ``[4, 4]`` ``R_rect_00`` as a rigid transform.
        T_cam0_velo: ``[4, 4]`` velodyne -> unrectified camera 0.
        T_velo_imu: ``[4, 4]`` IMU -> velodyne (identity when the file was not read).
        image_size: ``(h, w)`` from ``S_rect_0X``.
    """

    camera: int
    P_rect: np.ndarray
    R_rect: np.ndarray
    T_cam0_velo: np.ndarray
    T_velo_imu: np.ndarray
    image_size: tuple[int, int]

    @property
    def intrinsics(self) -> np.ndarray:
        """``[fx, fy, cx, cy]`` of the native rectified image."""
        return intrinsics_from_projection(self.P_rect)

    @property
    def T_cam_velo(self) -> np.ndarray:
        """``[4, 4]`` velodyne -> rectified camera X (its ``z`` is the depth)."""
        return camera_offset(self.P_rect) @ self.R_rect @ self.T_cam0_velo

    @property
    def T_cam_imu(self) -> np.ndarray:
        """``[4, 4]`` IMU -> rectified camera X."""
        return self.T_cam_velo @ self.T_velo_imu

    @property
    def P_velo_to_image(self) -> np.ndarray:
        """``[3, 4]`` the devkit's velodyne -> pixel matrix ``P_rect_0X R_rect_00 T_cam0_velo``."""
        return self.P_rect @ self.R_rect @ self.T_cam0_velo


def load_kitti_calibration(date_dir: str | os.PathLike, camera: int = 2, imu: bool = True) -> KittiCalibration:
    """Read the three calibration files of a KITTI raw recording day (``root/<date>/``).

    Args:
        date_dir: the folder holding ``calib_cam_to_cam.txt``, ``calib_velo_to_cam.txt`` and
            ``calib_imu_to_velo.txt``.
        camera: 2 or 3.
        imu: also read ``calib_imu_to_velo.txt`` (needed for poses from OXTS).

    Raises:
        FileNotFoundError / ValueError: a missing file or key, naming the file.

    Example:
        >>> calib = load_kitti_calibration("kitti_raw/2011_09_26")     # doctest: +SKIP
        >>> calib.intrinsics                                            # doctest: +SKIP
        array([721.5377, 721.5377, 609.5593, 172.854 ])
    """
    if camera not in (2, 3):
        raise ValueError(f"camera: expected 2 or 3, got {camera}")
    date_dir = Path(date_dir)
    c = f"0{camera}"
    cam = read_calib_file(date_dir / "calib_cam_to_cam.txt",
                          {"R_rect_00": 9, f"P_rect_{c}": 12, f"S_rect_{c}": 2})
    velo = read_calib_file(date_dir / "calib_velo_to_cam.txt", {"R": 9, "T": 3})
    T_velo_imu = np.eye(4)
    if imu:
        ins = read_calib_file(date_dir / "calib_imu_to_velo.txt", {"R": 9, "T": 3})
        T_velo_imu = _rigid(ins["R"], ins["T"])
    R_rect = np.eye(4)
    R_rect[:3, :3] = cam["R_rect_00"].reshape(3, 3)
    w, h = cam[f"S_rect_{c}"]
    return KittiCalibration(
        camera=camera,
        P_rect=cam[f"P_rect_{c}"].reshape(3, 4),
        R_rect=R_rect,
        T_cam0_velo=_rigid(velo["R"], velo["T"]),
        T_velo_imu=T_velo_imu,
        image_size=(int(round(h)), int(round(w))),
    )
