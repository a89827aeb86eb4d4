"""``deepv2cd lidar-poses``: camera poses of a KITTI raw drive from its velodyne scans, written beside it.

For a drive ``ROOT/<date>/<drive>_sync`` the poses of the rectified camera X go to
``<drive>_sync/poses_lidar_image_0X.txt`` (KITTI odometry format: camera-to-world, world = the
first frame's camera, one line per frame of ``velodyne_points/data``), with a JSON report beside
it (registration settings, forward/backward consistency, ATE/RPE, and the warp check: per frame
pair the photometric error of lidar points moved with these poses and with identity poses).
:class:`~deepv2cd.data.KITTIRaw` reads this file for a drive without OXTS.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..io.poses import save_poses_kitti
from ..utils.atomic import atomic_write_text
from .kitti_calib import load_kitti_calibration
from .kitti_velodyne import read_velodyne
from .lidar_odometry import (
    RegistrationConfig,
    camera_poses_from_lidar,
    consistency_report,
    lidar_odometry,
    photometric_errors,
    registrations,
    visible_points,
)
from .raster import read_rgb


def lidar_pose_file(drive_dir: str | os.PathLike, camera: int = 2) -> Path:
    """Where :func:`write_lidar_poses` puts the poses of ``camera`` for a drive folder."""
    return Path(drive_dir) / f"poses_lidar_image_0{camera}.txt"


def find_drives(root: str | os.PathLike) -> list[Path]:
    """The drive folders under ``root``: ``root`` itself when it is one, else ``root/<date>/*_sync``.

    Raises:
        FileNotFoundError / ValueError: no such folder, or no drive with ``velodyne_points/data`` in it.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: drive folder not found")
    if (root / "velodyne_points" / "data").is_dir():
        return [root]
    drives = sorted(p for p in root.glob("*/*_sync") if (p / "velodyne_points" / "data").is_dir())
    if not drives:
        raise ValueError(f"{root}: no KITTI raw drive with velodyne_points/data (expected a drive folder "
                         "<date>/<date>_drive_NNNN_sync or a KITTI raw root holding them)")
    return drives


def read_drive_scans(drive_dir: Path) -> tuple[list[int], list[np.ndarray]]:
    """Frame numbers and ``[P, 3]`` points of every scan of a drive; frames must be consecutive."""
    files = sorted((drive_dir / "velodyne_points" / "data").glob("*.bin"))
    if len(files) < 2:
        raise ValueError(f"{drive_dir / 'velodyne_points' / 'data'}: needs at least 2 scans, found {len(files)}")
    frames = [int(f.stem) for f in files]
    gaps = [a for a, b in zip(frames, frames[1:]) if b != a + 1]
    if gaps or frames[0] != 0:
        where = f"after frame {gaps[0]}" if gaps else f"first frame is {frames[0]}"
        raise ValueError(f"{drive_dir / 'velodyne_points' / 'data'}: scans must be frames 0, 1, 2, ... ({where})")
    return frames, [read_velodyne(f)[:, :3] for f in files]


def warp_check(drive_dir: Path, poses: np.ndarray, scans: list[np.ndarray], calib) -> list[dict]:
    """Per consecutive frame pair: grey-level L1 of the lidar points of frame k that the camera sees,
    looked up in frame k+1, with the poses and with identity poses."""
    image_dir = drive_dir / f"image_0{calib.camera}" / "data"
    rows = []
    T_cam_velo = calib.T_cam_velo
    previous = None
    for k in range(len(poses) - 1):
        path_i, path_j = image_dir / f"{k:010d}.png", image_dir / f"{k + 1:010d}.png"
        if not (path_i.is_file() and path_j.is_file()):
            previous = None
            continue
        image_i = previous if previous is not None else read_rgb(path_i)
        image_j = read_rgb(path_j)
        previous = image_j
        points = visible_points(scans[k] @ T_cam_velo[:3, :3].T + T_cam_velo[:3, 3], calib.intrinsics,
                                tuple(image_i.shape[-2:]))
        T_ji = poses[k + 1] @ np.linalg.inv(poses[k])
        with_pose, identity = photometric_errors(image_i, image_j, points, T_ji, calib.intrinsics)
        rows.append({"pair": [k, k + 1], "lidar_poses": with_pose, "identity": identity,
                     "ratio": with_pose / max(identity, 1e-9)})
    return rows


# The five-point check compares camera motions of frames this many apart, where the lidar poses
# move the camera at least MIN_CHECK_STEP_M a frame: a direction needs a step to be one.
CHECK_HOPS = (1, 2, 3)
MIN_CHECK_STEP_M = 0.05


def five_point_check(drive_dir: Path, poses: np.ndarray, calib, hops: tuple[int, ...] = CHECK_HOPS) -> dict:
    """How far the camera's motion by these poses lies from SIFT + five-point RANSAC on the images (a
    sensor independent of the lidar): per frame gap in ``hops``, the mean and median rotation and
    translation direction differences (degrees) over the pairs that moved at least
    :data:`MIN_CHECK_STEP_M` a frame and whose five-point pose is reliable."""
    from ..eval.classical import direction_deg, five_point_pose, rotation_deg, sift_features

    image_dir = drive_dir / f"image_0{calib.camera}" / "data"
    paths = [image_dir / f"{k:010d}.png" for k in range(len(poses))]
    features: dict[int, object] = {}  # the frames of the pairs at hand: a long drive's would fill the memory
    errors: dict[int, list[tuple[float, float]]] = {h: [] for h in hops}
    for k in range(len(poses)):
        for old in [i for i in features if i < k]:
            del features[old]
        for h in hops:
            if k + h >= len(poses) or not (paths[k].is_file() and paths[k + h].is_file()):
                continue
            motion = poses[k + h] @ np.linalg.inv(poses[k])
            if np.linalg.norm(motion[:3, 3]) < MIN_CHECK_STEP_M * h:
                continue
            for i in (k, k + h):
                if i not in features:
                    features[i] = sift_features(read_rgb(paths[i]))
            ref = five_point_pose(features[k], features[k + h], calib.intrinsics)
            if ref.reliable:
                errors[h].append((rotation_deg(motion, ref.pose), direction_deg(ref.pose, motion)))
    report = {}
    for h, rows in errors.items():
        rot, direction = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
        report[f"{h}_frames"] = {"pairs": len(rows)} | ({} if not rows else {
            "rotation_deg": {"mean": float(rot.mean()), "median": float(np.median(rot))},
            "direction_deg": {"mean": float(direction.mean()), "median": float(np.median(direction))}})
    return report


def write_lidar_poses(drive_dir: str | os.PathLike, camera: int = 2, out_dir: str | os.PathLike | None = None,
                      config: RegistrationConfig | None = None, backward: bool = True,
                      check_images: bool = True, verbose: bool = True) -> dict:
    """Register a drive's scans, write the camera poses and the report, return the report.

    Args:
        drive_dir: ``<date>/<drive>_sync`` (the calibration files are in its parent).
        camera: 2 (left colour) or 3.
        out_dir: write into this folder instead of the drive folder (same file names).
        config: :class:`RegistrationConfig`.
        backward: also register the drive in reverse and report the agreement.
        check_images: run the warp check and the five-point check on the images of ``image_0X``.
    """
    drive_dir = Path(drive_dir)
    config = config or RegistrationConfig()
    calib = load_kitti_calibration(drive_dir.parent, camera, imu=False)
    start = time.perf_counter()
    frames, scans = read_drive_scans(drive_dir)
    names = [f"{drive_dir.name} frame {f}" for f in frames]
    passes = 2 if backward else 1
    with tqdm(total=passes * registrations(len(scans), config.hops), desc=f"register {drive_dir.name}",
              unit="pair", disable=not verbose, file=sys.stderr, leave=False) as bar:
        def progress(done: int, total: int) -> None:  # one call per pair registered, in both passes
            bar.update(1)

        T_w_velo, inliers = lidar_odometry(scans, config, progress, names)
        T_back = lidar_odometry(scans[::-1], config, progress, names[::-1])[0] if backward else None
    poses = camera_poses_from_lidar(T_w_velo, calib.T_cam_velo)
    report: dict = {
        "drive": drive_dir.name,
        "camera": camera,
        "frames": len(frames),
        "method": ("small_gicp GICP scan-to-scan, constant-velocity start, trimmed re-alignment"
                   + (f"; each scan also registered to the next {config.hops} and the motions fused by a pose "
                      "graph (gtsam, Cauchy kernel)" if config.hops > 1 else "")),
        "config": dataclasses.asdict(config),
        "inlier_fraction": {"mean": float(inliers.mean()), "min": float(inliers.min())},
    }
    if T_back is not None:
        # re-index the reversed chain so that frame 0 is the world again
        T_back = T_back[::-1]
        T_back = np.linalg.inv(T_back[0]) @ T_back
        report["forward_backward"] = consistency_report(poses, camera_poses_from_lidar(T_back, calib.T_cam_velo))
    if check_images:
        rows = warp_check(drive_dir, poses, scans, calib)
        ratios = np.array([r["ratio"] for r in rows])
        report["warp_check"] = {"pairs": len(rows), "ratio_mean": float(ratios.mean()),
                                "ratio_max": float(ratios.max()), "pairs_better": int((ratios < 1).sum()),
                                "per_pair": rows}
        report["five_point_check"] = five_point_check(drive_dir, poses, calib)
    report["seconds"] = round(time.perf_counter() - start, 2)
    target = lidar_pose_file(Path(out_dir) if out_dir else drive_dir, camera)
    target.parent.mkdir(parents=True, exist_ok=True)
    save_poses_kitti(target, poses)
    atomic_write_text(target.with_suffix(".json"), json.dumps(report, indent=1) + "\n")
    if verbose:
        parts = [f"{target}: {len(frames)} poses"]
        fb, warp = report.get("forward_backward"), report.get("warp_check")
        if fb:
            rot, trans = fb["pair_rotation_deg"]["mean"], fb["pair_translation_m"]["mean"] * 100
            parts.append(f"path {fb['path_length_m']:.2f} m; forward/backward {rot:.3f} deg, {trans:.1f} cm per pair")
        if warp:
            parts.append(f"warp error lidar poses / identity: mean {warp['ratio_mean']:.2f}, "
                         f"worst {warp['ratio_max']:.2f}, better on {warp['pairs_better']} of {warp['pairs']} pairs")
        check = (report.get("five_point_check") or {}).get("1_frames", {})
        if "direction_deg" in check:
            parts.append(f"against five-point poses of the images: {check['rotation_deg']['mean']:.3f} deg of "
                         f"rotation, {check['direction_deg']['mean']:.2f} deg of direction ({check['pairs']} pairs)")
        print("; ".join(parts), file=sys.stderr)
    return report
