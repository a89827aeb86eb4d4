"""Camera poses of a KITTI raw drive from its velodyne scans (for drives without OXTS, or with bad GPS).

Consecutive scans are registered with generalized ICP (``small_gicp``), each pair started from the
previous pair's motion (constant velocity). Moving objects (the cars of dense traffic) are handled
by trimming: after a first alignment, the points whose nearest neighbour in the other scan lies
further than ``trim`` times the median distance are dropped and the pair is aligned again from
the first result, so the motion is the static scene's. Each scan is then registered to the scans
up to ``hops`` frames on as well, started from the chain, and a pose graph fuses all these motions
(:func:`~deepv2cd.data.pose_graph.fuse_motions`): a registration's error of a few millimetres,
which the chain keeps in every step, averages out over the longer steps.

The chain ``T_w_velo(k)`` (velodyne k -> velodyne 0) becomes world-to-camera poses of the
rectified camera with the calibration: ``g_k = T_cam_velo inv(T_w_velo(k)) inv(T_cam_velo)``,
whose world is the first frame's camera (``g_0 = I``), as KITTI odometry's files put it.

Checks that need no ground truth (:func:`consistency_report`, :func:`warp_check`): the drive
registered backwards must give the same motion, and warping each frame into its neighbour with
the lidar depth and these poses must match the images much better than with identity poses.

Example:
    >>> files = sorted(Path(drive, "velodyne_points/data").glob("*.bin"))   # doctest: +SKIP
    >>> scans = [read_velodyne(p)[:, :3] for p in files]                  # doctest: +SKIP
    >>> T_w_velo = lidar_odometry(scans)                              # doctest: +SKIP
    >>> g = camera_poses_from_lidar(T_w_velo, calib.T_cam_velo)       # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ..io.poses import rigid_inverse


def _need_small_gicp():
    try:
        import small_gicp
    except ImportError:
        raise ImportError("lidar registration needs the small-gicp package: pip install 'deepv2cd[lidar]'") from None
    return small_gicp


@dataclass(frozen=True)
class RegistrationConfig:
    """Settings of the scan-to-scan registration.

    Attributes:
        min_range, max_range: points nearer or further than this (metres) are left out (the
            ego car's own returns; sparse, noisy far returns).
        voxel: down-sampling resolution (metres) before the registration.
        max_distance: largest point-to-point correspondence distance (metres).
        trim: points further than ``trim`` x the median nearest-neighbour distance after the first
            alignment are dropped before the second (0 = one alignment, no trimming).
        iterations: GICP iterations per alignment.
        hops: each scan is registered to the next ``hops`` scans (the first of them is the chain's),
            and a pose graph fuses all these motions (1: the chain alone, no gtsam needed).
    """

    min_range: float = 3.0
    max_range: float = 80.0
    voxel: float = 0.25
    max_distance: float = 1.0
    trim: float = 1.5
    iterations: int = 30
    # On the shared real drive (3-20 cm a frame), the direction of the camera's motion between
    # frames 1, 2 and 3 apart, against SIFT five-point poses of the images (an independent sensor):
    # 1.9 degrees for the chain alone, 0.9 / 0.9 / 0.9 with 4 hops, 0.9 / 0.6 / 0.6 with 8.
    hops: int = 8

    def __post_init__(self) -> None:
        if not isinstance(self.hops, int) or self.hops < 1:
            raise ValueError(f"hops: expected a whole number >= 1, got {self.hops!r}")


def _crop(points: np.ndarray, cfg: RegistrationConfig) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)[:, :3]
    r = np.linalg.norm(points, axis=1)
    return points[(r > cfg.min_range) & (r < cfg.max_range)]


@dataclass
class PreparedScan:
    """A scan as the registration reads it (:func:`prepare_scan`): cropped to the config's ranges,
    down-sampled, with its covariances and search trees. :func:`lidar_odometry` prepares each scan
    once for the chain and once for the longer hops, where it is registered to several others: a
    third of the time of a drive."""

    cloud: Any  # small_gicp.PointCloud
    tree: Any  # small_gicp.KdTree
    points: np.ndarray  # [M, 3] the down-sampled points
    nearest: Any = None  # scipy.spatial.cKDTree of ``points``, built when the scan is first a target


def prepare_scan(points: np.ndarray, config: RegistrationConfig | None = None) -> PreparedScan:
    """``points`` ``[P, >=3]`` (metres) ready for :func:`register_pair`.

    Raises:
        ValueError: fewer than 100 points between ``config.min_range`` and ``config.max_range``.
    """
    sg = _need_small_gicp()
    config = config or RegistrationConfig()
    kept = _crop(points, config)
    if len(kept) < 100:
        raise ValueError(f"a scan has too few points between {config.min_range} and {config.max_range} m "
                         f"to register ({len(kept)})")
    cloud, tree = sg.preprocess_points(kept, downsampling_resolution=config.voxel, num_threads=1)
    return PreparedScan(cloud, tree, cloud.points()[:, :3])


def register_pair(target: np.ndarray | PreparedScan, source: np.ndarray | PreparedScan,
                  init: np.ndarray | None = None, config: RegistrationConfig | None = None) -> tuple[np.ndarray, float]:
    """``T_target_source`` (``[4, 4]``, source points -> target frame) of two scans, and the inlier fraction.

    Args:
        target, source: ``[P, >=3]`` points (metres), or scans from :func:`prepare_scan` with the same config.
        init: initial ``T_target_source`` (identity when None).
        config: :class:`RegistrationConfig`.

    Example:
        >>> T, inliers = register_pair(scan0, scan1)   # doctest: +SKIP
    """
    sg = _need_small_gicp()
    config = config or RegistrationConfig()
    tgt = target if isinstance(target, PreparedScan) else prepare_scan(target, config)
    src = source if isinstance(source, PreparedScan) else prepare_scan(source, config)
    T = np.eye(4) if init is None else np.asarray(init, dtype=np.float64)

    def align(cloud) -> np.ndarray:
        result = sg.align(tgt.cloud, cloud, tgt.tree, init_T_target_source=T, registration_type="GICP",
                          max_correspondence_distance=config.max_distance, max_iterations=config.iterations,
                          num_threads=1)
        return np.asarray(result.T_target_source)

    T = align(src.cloud)
    if config.trim <= 0:
        return T, 1.0
    # Trimming: the static scene agrees after the first alignment, moving objects do not.
    if tgt.nearest is None:
        from scipy.spatial import cKDTree

        tgt.nearest = cKDTree(tgt.points)
    moved = src.points @ T[:3, :3].T + T[:3, 3]
    distance, _ = tgt.nearest.query(moved)
    keep = distance <= config.trim * max(float(np.median(distance)), 1e-3)
    inliers = float(keep.mean())
    trimmed = sg.PointCloud(src.points[keep])
    sg.estimate_covariances(trimmed, num_neighbors=10, num_threads=1)
    return align(trimmed), inliers


def registrations(num_scans: int, hops: int) -> int:
    """How many pairs :func:`lidar_odometry` registers: each scan with the next ``hops`` scans (fewer at
    the end of the drive)."""
    return sum(min(hops, num_scans - 1 - k) for k in range(num_scans - 1))


def lidar_odometry(scans: Sequence[np.ndarray], config: RegistrationConfig | None = None,
                   progress=None, names: Sequence[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Register a drive's scans: ``T_w_velo`` ``[N, 4, 4]`` (velodyne k -> velodyne 0) and the
    consecutive pairs' inlier fractions ``[N-1]``.

    Consecutive scans are chained, each pair started from the previous pair's motion (constant
    velocity); with ``config.hops`` > 1 each scan is also registered to the scans up to ``hops``
    frames on, started from the chain, and :func:`~deepv2cd.data.pose_graph.fuse_motions` fuses
    every motion into the trajectory.

    Args:
        scans: N scans ``[P, >=3]`` in time order.
        config: :class:`RegistrationConfig`.
        progress: optional callable ``progress(done, total)``, once per pair registered
            (:func:`registrations` of them).
        names: what to call each scan in an error (default: its index in ``scans``).

    Raises:
        ValueError: fewer than 2 scans, or a scan with too few points (named).
        ImportError: ``hops`` > 1 without gtsam installed (before any registration).
    """
    if len(scans) < 2:
        raise ValueError(f"lidar odometry needs at least 2 scans, got {len(scans)}")
    config = config or RegistrationConfig()
    fuse = config.hops > 1 and len(scans) > 2  # two scans have no pair but the consecutive one
    if fuse:
        from .pose_graph import fuse_motions, need_gtsam

        need_gtsam()
    total, done = registrations(len(scans), config.hops), 0
    prepared: dict[int, PreparedScan] = {}

    def scan(k: int) -> PreparedScan:  # the scans of the registrations at hand, prepared once a pass
        if k not in prepared:
            try:
                prepared[k] = prepare_scan(scans[k], config)
            except ValueError as exc:
                raise ValueError(f"scan {names[k] if names is not None else k}: {exc}") from None
        return prepared[k]

    def forget_before(k: int) -> None:
        for old in [i for i in prepared if i < k]:
            del prepared[old]

    poses = [np.eye(4)]
    inliers = []
    motion = np.eye(4)
    edges = []
    for k in range(1, len(scans)):
        forget_before(k - 1)
        motion, fraction = register_pair(scan(k - 1), scan(k), init=motion, config=config)
        poses.append(poses[-1] @ motion)
        inliers.append(fraction)
        edges.append((k - 1, k, motion))
        done += 1
        if progress is not None:
            progress(done, total)
    chain = np.stack(poses)
    if not fuse:
        return chain, np.asarray(inliers)
    prepared.clear()
    for k in range(len(scans) - 2):
        forget_before(k)
        for j in range(k + 2, min(k + config.hops, len(scans) - 1) + 1):
            start = rigid_inverse(chain[k]) @ chain[j]
            edges.append((k, j, register_pair(scan(k), scan(j), init=start, config=config)[0]))
            done += 1
            if progress is not None:
                progress(done, total)
    return fuse_motions(chain, edges), np.asarray(inliers)


def camera_poses_from_lidar(T_w_velo: np.ndarray, T_cam_velo: np.ndarray) -> np.ndarray:
    """World-to-camera poses ``[N, 4, 4]`` of the camera rigidly mounted at ``T_cam_velo`` (world = camera 0).

    ``g_k = T_cam_velo inv(T_w_velo(k)) inv(T_cam_velo)``: a point of camera 0 goes to velodyne 0,
    to velodyne k, then to camera k.

    Example:
        >>> T = np.tile(np.eye(4), (2, 1, 1)); T[1, 0, 3] = 1.0    # velodyne moves 1 m forward (x)
        >>> C = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1.0]])  # x forward -> z
        >>> camera_poses_from_lidar(T, C)[1][:3, 3]                 # the world moves 1 m towards the camera
        array([ 0.,  0., -1.])
    """
    T_cam_velo = np.asarray(T_cam_velo, dtype=np.float64)
    return T_cam_velo @ rigid_inverse(np.asarray(T_w_velo, dtype=np.float64)) @ rigid_inverse(T_cam_velo)


def _angle_deg(R: np.ndarray) -> np.ndarray:
    cos = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def relative_motions(poses: np.ndarray) -> np.ndarray:
    """``[N-1, 4, 4]`` motion between consecutive world-to-camera poses: ``g_{k+1} inv(g_k)``."""
    return poses[1:] @ rigid_inverse(poses[:-1])


def consistency_report(forward: np.ndarray, backward: np.ndarray) -> dict:
    """How well two estimates of the same trajectory (world-to-camera ``[N, 4, 4]``) agree.

    ``forward`` registers the drive in time order, ``backward`` in reverse (then re-indexed), so
    their disagreement bounds the registration error without ground truth. Reported: per
    consecutive pair the rotation (degrees) and translation (metres) of ``inv(M_f) M_b``, and the
    trajectory ATE (RMSE of camera centres after SE(3) alignment) and RPE (consecutive frames) as
    the ``evo`` package computes them when it is installed.
    """
    mf, mb = relative_motions(forward), relative_motions(backward)
    diff = rigid_inverse(mf) @ mb
    rot = _angle_deg(diff[:, :3, :3])
    trans = np.linalg.norm(diff[:, :3, 3], axis=1)
    step = np.linalg.norm(mf[:, :3, 3], axis=1)
    report = {
        "pairs": int(len(mf)),
        "path_length_m": float(step.sum()),
        "step_m": {"mean": float(step.mean()), "max": float(step.max())},
        "pair_rotation_deg": {"mean": float(rot.mean()), "max": float(rot.max())},
        "pair_translation_m": {"mean": float(trans.mean()), "max": float(trans.max())},
    }
    report.update(evo_trajectory_errors(backward, forward))
    return report


def evo_trajectory_errors(reference: np.ndarray, estimate: np.ndarray) -> dict:
    """ATE (translation RMSE after SE(3) alignment) and RPE (1-frame translation and rotation RMSE) by ``evo``.

    Args:
        reference, estimate: world-to-camera poses ``[N, 4, 4]``.

    Returns:
        ``{"ate_m", "ate_alignment", "rpe_m", "rpe_deg"}`` (alignment ``"se3"``, or ``"origin"`` where the
        camera centres lie on a line and no SE(3) fit is unique), or ``{}`` when ``evo`` is not installed.
    """
    try:
        from ..eval.trajectory import trajectory_errors

        e = trajectory_errors(estimate, reference, correct_scale=False)
    except ImportError:
        return {}
    return {"ate_m": e["ate_m"], "ate_alignment": e["alignment"], "rpe_m": e["rpe_m"], "rpe_deg": e["rpe_deg"]}


def _sample(grey: torch.Tensor, uv: np.ndarray) -> torch.Tensor:
    """Bilinear samples ``[P]`` of a ``[1, H, W]`` image at pixel coordinates ``uv`` ``[P, 2]``."""
    from ..geometry.warp import sample

    return sample(grey[None], torch.from_numpy(uv).float()[None, None])[0, 0, 0]


def photometric_errors(image_i: torch.Tensor, image_j: torch.Tensor, points_i: np.ndarray, T_ji: np.ndarray,
                       intrinsics: np.ndarray) -> tuple[float, float]:
    """Mean grey-level L1 error of lidar points seen in frame i, looked up in frame j: with ``T_ji`` and with identity.

    Args:
        image_i, image_j: ``[3, H, W]`` images in [0, 1].
        points_i: ``[P, 3]`` points in camera i (metres).
        T_ji: ``[4, 4]`` camera i -> camera j.
        intrinsics: ``[fx, fy, cx, cy]``.

    Only points that land inside both images with either pose are counted, so both numbers use the
    same points.
    """
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    H, W = image_i.shape[-2:]

    def pixels(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = X[:, 2]
        uv = np.stack([fx * X[:, 0] / np.maximum(z, 1e-6) + cx, fy * X[:, 1] / np.maximum(z, 1e-6) + cy], 1)
        ok = (z > 0.5) & (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
        return uv, ok

    uv_i, ok_i = pixels(points_i)
    uv_j, ok_j = pixels(points_i @ T_ji[:3, :3].T + T_ji[:3, 3])
    ok = ok_i & ok_j
    if ok.sum() < 50:
        raise ValueError(f"only {int(ok.sum())} lidar points are seen in both frames")
    gi, gj = image_i.float().mean(0, keepdim=True), image_j.float().mean(0, keepdim=True)
    ref = _sample(gi, uv_i[ok])
    with_pose = (_sample(gj, uv_j[ok]) - ref).abs().mean()
    identity = (_sample(gj, uv_i[ok]) - ref).abs().mean()
    return float(with_pose), float(identity)


def visible_points(points: np.ndarray, intrinsics: np.ndarray, size: tuple[int, int], window: int = 7,
                   tolerance: float = 0.1) -> np.ndarray:
    """The camera-frame points ``[Q, 3]`` of a scan that the camera sees (occluded ones removed).

    The lidar sits above and behind the camera, so it sees surfaces the camera does not: they
    project among the pixels of the object in front. A point is kept when it is the nearest of its
    pixel and no more than ``tolerance`` (relative) behind the nearest point in a ``window`` x
    ``window`` neighbourhood; the kept points are returned at their pixel centres.

    Args:
        points: ``[P, 3]`` points in the camera frame (metres).
        intrinsics: ``[fx, fy, cx, cy]``.
        size: ``(H, W)`` of the image.
    """
    from .kitti_velodyne import velodyne_depth

    depth = torch.from_numpy(velodyne_depth(points, np.eye(4), intrinsics, size))
    filled = torch.where(depth > 0, depth, torch.full_like(depth, 1e6))
    nearest = -torch.nn.functional.max_pool2d(-filled[None, None], window, 1, window // 2)[0, 0]
    v, u = torch.nonzero((depth > 0) & (depth <= nearest * (1 + tolerance)), as_tuple=True)
    z = depth[v, u].double().numpy()
    fx, fy, cx, cy = (float(x) for x in intrinsics)
    return np.stack([(u.numpy() - cx) * z / fx, (v.numpy() - cy) * z / fy, z], axis=1)
