"""A classical two-view reference for video without ground truth: SIFT matches and five-point RANSAC.

On a user's own clip there are no true poses, but where the scene is static and textured the
classical pipeline (SIFT features, Lowe's ratio test, Nister's five-point solver inside OpenCV's
USAC framework, the cheirality check of ``cv2.recoverPose``) recovers the relative rotation to about 0.1 degree and the
translation direction to about 1 degree on KITTI at full resolution. That makes it a yardstick for
the learned poses where nothing else is: :func:`five_point_pose` gives the pose of one frame
relative to another, and :func:`reference_agreement` scores a clip's predicted poses against it,
beside identity poses (the score of predicting no rotation at all).

The reference is only as good as its matches. It fails where most of the image moves (dense traffic
that moves with the camera: about 0.09 degrees against the lidar's on ``real_kitti_traffic``,
worse than identity poses there) and on blurred or textureless frames (few inliers). Each pair
therefore carries its inlier count and ratio, and :attr:`FivePointPose.reliable` keeps only
well-supported ones. On blurred video frames, where SIFT finds too few matches, corners tracked from
one frame into the next (:func:`tracked_pose`, :mod:`.tracking`) often still give a well-supported pose.

Needs OpenCV (``pip install opencv-python-headless``).

Example:
    >>> ref = five_point_pose(key_rgb, other_rgb, K)          # doctest: +SKIP
    >>> ref.pose, ref.inliers, ref.reliable                    # doctest: +SKIP
"""

from __future__ import annotations

import hashlib
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
import torch

from ..geometry import intrinsics_matrix, rotation_angle
from ._opencv import grey_uint8 as _grey_uint8
from ._opencv import need_cv2 as _need_cv2
from .tracking import SMOOTHED_PASS_SIGMA, track_corners

# A pair is trusted with at least this many RANSAC inliers making up at least this share of the
# ratio-test matches: on the demo clips the KITTI pairs have 300-620 inliers at 84-90 %, the blurred
# ScanNet ones 0-34 at 0-55 %, where plain RANSAC's solution changed from one seed to the next.
MIN_INLIERS = 100
MIN_INLIER_RATIO = 0.5
# Tracked corners (:func:`tracked_pose`) that agree almost to a match are trusted from fewer: a turn
# of 14 degrees across blurred frames left 89 tracks of 94 in the overlap, and their pose was 3.4
# degrees off where the motion network's was 50. Random consensus at this share is out of reach.
MIN_TRACKED_INLIERS = 50
MIN_TRACKED_INLIER_RATIO = 0.9
# Triangulated inliers further than this many baselines count as in front (at infinity).
CHEIRALITY_DISTANCE = 1e6
# OpenCV's USAC_ACCURATE: the five-point solver in graph-cut RANSAC with local optimisation, whose
# best model is refitted on its inliers. Plain cv2.RANSAC keeps the best 5-point sample's model as it
# is: on a real stereo pair (Middlebury's Motorcycle) it is 0.62 degrees off in rotation and 2.0 in
# translation direction where USAC_ACCURATE is 0.03 and 0.26; on 48 SynthDrive pairs at 192 x 576,
# 0.154 / 1.60 against 0.045 / 0.58; the median over 26 real stereo-rig pairs, 1.00 / 1.98 against
# 0.38 / 0.66. It is deterministic (its own fixed seed) and no slower.
ESSENTIAL_METHOD = "USAC_ACCURATE"
# RANSAC runs at these multiples of its epipolar threshold, and the essential matrix with the lowest
# cost over all the matches (:func:`selection_cost`) wins. Matched points are often far more precise
# than the 1 pixel that RANSAC lets pass (tracked corners to about 0.1): within that pixel a wrong
# turn traded for a wrong translation keeps as many matches as the right pose, and RANSAC stops
# there. On 66 SynthRoom pairs the tracked poses' mean translation direction error goes from 11.1 to
# 9.8 degrees (median 3.6 to 2.5); the stereo rig's reliable SIFT poses, from 0.69 / 4.1 degrees to
# 0.31 / 0.62. Where matches are coarser (SIFT on the real traffic drive) little changes: 1.79
# degrees of direction error before, 1.82 after.
RANSAC_THRESHOLD_STEPS = (1.0, 0.5, 0.25)
# The cost that picks among them, by matcher: (kind, scale as a share of RANSAC's threshold). SIFT's
# keypoints sit to a few tenths of a pixel: Cauchy's cost at half the threshold
# (:func:`robust_epipolar_cost`). Tracked corners of a scene that holds still end about 0.13 px from
# their epipolar lines (SynthRoom at 480 x 640, corners of even texture): a truncated quadratic at a
# quarter of the threshold (:func:`truncated_epipolar_cost`, MSAC's) counts those that fit that
# well, so that people walking through the frame (30 % of the tracks on them, and the camera
# stepping 9 cm) no longer bend the pose towards their motion: on such a SynthRoom walk the rotation
# error fell from 0.81 to 0.06 degrees and the direction error from 28 to 2.7 (22 pairs), where
# Cauchy's cost at a quarter of the threshold still leaves 0.77 / 26. SIFT's poses on the real stereo
# rig go from 0.33 / 5.8 to 0.59 / 8.2 under it, so SIFT keeps Cauchy's.
SELECTION_COST = {"sift": ("cauchy", 0.5), "tracks": ("truncated", 0.25)}


@dataclass(frozen=True)
class FivePointPose:
    """A relative pose from :func:`five_point_pose`.

    Attributes:
        pose: ``[4, 4]`` float64 mapping points of the first frame's camera into the second's
            (``x1 = R x0 + t``, the project's world-to-camera convention with the first frame as
            the world), with a unit translation (two views have no scale); None if it failed.
        matches: ratio-test matches; inliers: those RANSAC kept and that lie in front of both cameras.
        points0, points1: ``[inliers, 2]`` pixel coordinates of those inliers in each image (x, y).
        matcher: where the matches came from: ``"sift"`` (:func:`five_point_pose`) or ``"tracks"``
            (:func:`tracked_pose`).
    """

    pose: np.ndarray | None
    matches: int
    inliers: int
    points0: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False, compare=False)
    points1: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False, compare=False)
    matcher: str = "sift"

    @property
    def inlier_ratio(self) -> float:
        return self.inliers / self.matches if self.matches else 0.0

    @property
    def reliable(self) -> bool:
        """Enough well-distributed support to serve as a reference (see :data:`MIN_INLIERS`; tracked
        corners also with :data:`MIN_TRACKED_INLIERS` at :data:`MIN_TRACKED_INLIER_RATIO`)."""
        if self.pose is None:
            return False
        if self.inliers >= MIN_INLIERS and self.inlier_ratio >= MIN_INLIER_RATIO:
            return True
        return (self.matcher == "tracks" and self.inliers >= MIN_TRACKED_INLIERS
                and self.inlier_ratio >= MIN_TRACKED_INLIER_RATIO)


def _camera_matrix(K) -> np.ndarray:
    k = np.asarray(K.detach().cpu() if isinstance(K, torch.Tensor) else K, dtype=np.float64)
    if k.shape == (4,):
        return intrinsics_matrix(torch.from_numpy(k)).numpy()
    if k.shape != (3, 3):
        raise ValueError(f"K: expected (fx, fy, cx, cy) or a 3x3 matrix, got shape {list(k.shape)}")
    return k


# The features of the last frames seen, by the bytes of their grey levels: sliding windows over a
# video (``deepv2cd predict``) match each frame in two or three windows, and SIFT is most of the
# matching's time. 16 frames of 4000 features hold about 33 MB.
FEATURE_CACHE_FRAMES = 16
_feature_cache: OrderedDict = OrderedDict()
_feature_cache_lock = threading.Lock()


def sift_features(image, features: int = 4000):
    """SIFT keypoints ``[M, 2]`` (x, y pixels) and descriptors ``[M, 128]`` of one image (grey levels).

    ``image``: ``[3, H, W]`` tensor in [0, 255] or ``[H, W, 3]`` / ``[H, W]`` uint8; ``features``:
    the most keypoints kept. Computed once per frame, matched against many (:func:`five_point_pose`);
    the last :data:`FEATURE_CACHE_FRAMES` frames' features are kept, keyed by their grey levels, so
    a frame seen again (the next window of a video) is not described again. The arrays returned are
    shared with that cache: read them, do not write into them.
    """
    cv2 = _need_cv2()
    grey = _grey_uint8(image)
    key = (hashlib.blake2b(grey.tobytes(), digest_size=16).digest(), grey.shape, int(features))
    with _feature_cache_lock:
        if key in _feature_cache:
            _feature_cache.move_to_end(key)
            return _feature_cache[key]
    keypoints, descriptors = cv2.SIFT_create(features).detectAndCompute(grey, None)
    points = np.float64([k.pt for k in keypoints]).reshape(-1, 2)
    result = points, (np.zeros((0, 128), np.float32) if descriptors is None else descriptors), grey.shape
    for array in result[:2]:
        array.setflags(write=False)
    with _feature_cache_lock:
        _feature_cache[key] = result
        while len(_feature_cache) > FEATURE_CACHE_FRAMES:
            _feature_cache.popitem(last=False)
    return result


def five_point_pose(image0, image1, K, features: int = 4000, ratio: float = 0.8,
                    threshold_px: float = 1.0) -> FivePointPose:
    """The pose of ``image1``'s camera relative to ``image0``'s from SIFT matches and five-point RANSAC.

    Args:
        image0, image1: ``[3, H, W]`` tensors in [0, 255] or ``[H, W, 3]`` uint8 arrays (RGB), same
            size; or either one's :func:`sift_features` (computed once for many pairs).
        K: ``(fx, fy, cx, cy)`` or ``[3, 3]`` in pixels of these images.
        features: SIFT keypoints per image; ratio: Lowe's ratio test; threshold_px: RANSAC's
            epipolar distance. The result is deterministic (:data:`ESSENTIAL_METHOD`).

    Returns:
        :class:`FivePointPose` (``pose`` None when fewer than 5 matches are left).
    """
    cv2 = _need_cv2()
    (p0, d0, size0), (p1, d1, size1) = (x if isinstance(x, tuple) else sift_features(x, features)
                                        for x in (image0, image1))
    if size0 != size1:
        raise ValueError(f"images: expected the same size, got {size0[::-1]} and {size1[::-1]} (W x H)")
    if len(p0) < 5 or len(p1) < 5:
        return FivePointPose(None, 0, 0)
    pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(d0, d1, k=2)
    good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    return pose_from_matches(p0[[m.queryIdx for m in good]].reshape(-1, 2),
                             p1[[m.trainIdx for m in good]].reshape(-1, 2), K, threshold_px)


def pose_from_matches(points0: np.ndarray, points1: np.ndarray, K, threshold_px: float = 1.0,
                      matcher: str = "sift") -> FivePointPose:
    """The relative pose that five-point RANSAC (:data:`ESSENTIAL_METHOD`) fits to matched pixels.

    Args:
        points0, points1: ``[M, 2]`` pixel coordinates (x, y) of the same points in two images.
        K: ``(fx, fy, cx, cy)`` or ``[3, 3]`` for both; threshold_px: RANSAC's epipolar distance;
        matcher: what matched them, "sift" or "tracks": the cost that picks among RANSAC's runs
            (:data:`SELECTION_COST`), and the name the result carries (:attr:`FivePointPose.matcher`).

    RANSAC runs at each of :data:`RANSAC_THRESHOLD_STEPS` times ``threshold_px``; the essential
    matrix with the lowest :func:`selection_cost` for ``matcher`` wins, and its inliers are the
    matches within ``threshold_px`` of it (Sampson distance) in front of both cameras.

    Returns:
        :class:`FivePointPose` with ``matches = M`` (``pose`` None when RANSAC finds no model).

    Example:
        >>> ref = pose_from_matches(p0, p1, (718.9, 718.9, 607.2, 185.2))   # doctest: +SKIP
    """
    cv2 = _need_cv2()
    Km = _camera_matrix(K)
    p0, p1 = np.asarray(points0, np.float64).reshape(-1, 2), np.asarray(points1, np.float64).reshape(-1, 2)
    if len(p0) != len(p1):
        raise ValueError(f"points: expected as many in each image, got {len(p0)} and {len(p1)}")
    if matcher not in SELECTION_COST:
        raise ValueError(f"matcher: expected one of {sorted(SELECTION_COST)}, got {matcher!r}")
    failed = FivePointPose(None, len(p0), 0, matcher=matcher)
    if len(p0) < 5:
        return failed
    best, best_cost = None, math.inf
    for step in RANSAC_THRESHOLD_STEPS:  # the tighter runs find the pose that precise matches pin down
        try:
            E, _ = cv2.findEssentialMat(p0, p1, Km, method=getattr(cv2, ESSENTIAL_METHOD), prob=0.999,
                                        threshold=step * threshold_px)
        except cv2.error:  # a degenerate sample set (all matches on a line or a point) fails inside the solver
            continue
        if E is None or E.shape[0] < 3 or E.shape[1] != 3:
            continue
        E = E[:3]  # several solutions stacked: the first
        cost = selection_cost(p0, p1, E, Km, threshold_px, matcher)
        if cost < best_cost:
            best, best_cost = E, cost
    if best is None:
        return failed
    # the inliers: within threshold_px of the winner's epipolar lines, and in front of both cameras
    # (the cheirality check; OpenCV's default also drops those further than 50 baselines: a long
    # lens, or a short step of a car, most of the scene)
    mask = (sampson_distance(p0, p1, _fundamental(best, Km)) < threshold_px).astype(np.uint8)[:, None]
    inliers, R, t, mask, _ = cv2.recoverPose(best, p0, p1, Km, distanceThresh=CHEIRALITY_DISTANCE, mask=mask)
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = R, t[:, 0] / max(np.linalg.norm(t), 1e-12)
    keep = mask.ravel() > 0
    return FivePointPose(pose, len(p0), int(inliers), p0[keep], p1[keep], matcher=matcher)


def _fundamental(E: np.ndarray, Km: np.ndarray) -> np.ndarray:
    Ki = np.linalg.inv(Km)
    return Ki.T @ E @ Ki


def sampson_distance(points0: np.ndarray, points1: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Sampson distance in pixels of each match to the epipolar geometry of a fundamental matrix.

    The first-order distance of the match ``(p0, p1)`` to the nearest pair that satisfies
    ``p1^T F p0 = 0`` exactly (Hartley & Zisserman, eq. 11.9).

    Args:
        points0, points1: ``[M, 2]`` pixel coordinates (x, y); F: ``[3, 3]``, any scale.

    Returns:
        ``[M]`` distances in pixels (NaN for every match where ``F`` is zero).

    Example:
        >>> F = np.array([[0.0, 0, 0], [0, 0, -1], [0, 1, 0]])     # a rectified pair: same rows
        >>> sampson_distance(np.array([[5.0, 10.0]]), np.array([[2.0, 12.0]]), F).round(4)
        array([1.4142])
    """
    F = np.asarray(F, np.float64)
    if not np.abs(F).max() > 0:
        return np.full(len(points0), np.nan)
    x0 = np.c_[points0, np.ones(len(points0))]
    x1 = np.c_[points1, np.ones(len(points1))]
    Fx0, Ftx1 = x0 @ F.T, x1 @ F
    num = np.sum(x1 * Fx0, 1) ** 2
    den = Fx0[:, 0] ** 2 + Fx0[:, 1] ** 2 + Ftx1[:, 0] ** 2 + Ftx1[:, 1] ** 2
    return np.sqrt(num / np.maximum(den, 1e-30))


def sampson_error(points0: np.ndarray, points1: np.ndarray, pose: np.ndarray, K) -> np.ndarray:
    """Sampson distance in pixels of each match to the epipolar geometry of ``pose``.

    :func:`sampson_distance` with ``F = K^-T [t]x R K^-1``; the translation's length does not matter.

    Args:
        points0, points1: ``[M, 2]`` pixel coordinates; pose: ``[4, 4]`` (``x1 = R x0 + t``);
        K: ``(fx, fy, cx, cy)`` or ``[3, 3]``.

    Returns:
        ``[M]`` distances in pixels (NaN for every match where ``t`` is zero: no epipolar geometry).
    """
    E = _essential(pose)
    if E is None:
        return np.full(len(points0), np.nan)
    return sampson_distance(points0, points1, _fundamental(E, _camera_matrix(K)))


def _essential(pose: np.ndarray) -> np.ndarray | None:
    """``[t]x R`` of ``pose`` with ``t`` made unit length; None where ``t`` is zero."""
    R, t = np.asarray(pose, dtype=np.float64)[:3, :3], np.asarray(pose, dtype=np.float64)[:3, 3]
    n = np.linalg.norm(t)
    if n < 1e-12:
        return None
    return np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) / n @ R


def robust_epipolar_cost(points0: np.ndarray, points1: np.ndarray, E: np.ndarray, K, scale_px: float) -> float:
    """Cauchy's robust cost ``sum log(1 + (d / scale_px)^2)`` of the matches' Sampson distances ``d``
    (:func:`sampson_distance`) to an essential matrix ``E`` (``[3, 3]``, for cameras ``K``): lower
    is a better fit; an outlier adds a few units however far it lies, an inlier almost nothing."""
    d = _distances_to(points0, points1, E, K)
    return float(np.sum(np.log1p((d / scale_px) ** 2))) if np.isfinite(d).all() else math.inf


def truncated_epipolar_cost(points0: np.ndarray, points1: np.ndarray, E: np.ndarray, K, scale_px: float) -> float:
    """MSAC's truncated quadratic ``sum min(d, scale_px)^2`` of the matches' Sampson distances ``d``
    (:func:`sampson_distance`) to an essential matrix ``E``: every match beyond ``scale_px`` costs
    the same, so the essential matrix that the most matches fit to within ``scale_px`` wins."""
    d = _distances_to(points0, points1, E, K)
    return float(np.sum(np.minimum(d, scale_px) ** 2)) if not np.isnan(d).any() else math.inf


def _distances_to(points0: np.ndarray, points1: np.ndarray, E: np.ndarray, K) -> np.ndarray:
    """The matches' Sampson distances in pixels to the essential matrix ``E`` of cameras ``K``."""
    return sampson_distance(points0, points1, _fundamental(np.asarray(E, np.float64), _camera_matrix(K)))


def selection_cost(points0: np.ndarray, points1: np.ndarray, E: np.ndarray, K, threshold_px: float,
                   matcher: str = "sift") -> float:
    """The cost by which :func:`pose_from_matches` picks among its RANSAC runs' essential matrices:
    :data:`SELECTION_COST`'s for ``matcher`` ("sift" or "tracks"), at its share of ``threshold_px``."""
    if matcher not in SELECTION_COST:
        raise ValueError(f"matcher: expected one of {sorted(SELECTION_COST)}, got {matcher!r}")
    kind, share = SELECTION_COST[matcher]
    cost = truncated_epipolar_cost if kind == "truncated" else robust_epipolar_cost
    return cost(points0, points1, E, K, share * threshold_px)


def tracked_pose(image0, image1, K, threshold_px: float = 1.0, smoothing: float = SMOOTHED_PASS_SIGMA,
                 **options) -> FivePointPose:
    """:func:`five_point_pose` from tracked corners (:func:`track_corners`) instead of SIFT matches.

    For consecutive frames of a video; ``options`` go to :func:`track_corners`. The corners are
    tracked twice, in the frames as they are and in the frames smoothed by a Gaussian of
    ``smoothing`` pixels (0: once, as they are), and each set of tracks gets its pose
    (:func:`pose_from_matches`); of the reliable ones (:attr:`FivePointPose.reliable`; where none
    is, of all), the pose that fits the two sets together the better (the tracks'
    :func:`selection_cost` over their union) wins, with its own tracks as its matches.
    Motion blur that differs from frame to frame biases the tracks of the frames as they are;
    on sharp frames they are the more precise. The result's :attr:`FivePointPose.matcher` is
    ``"tracks"``.

    Example:
        >>> ref = tracked_pose(frame0_rgb, frame1_rgb, K)        # doctest: +SKIP
    """
    grey0, grey1 = _grey_uint8(image0), _grey_uint8(image1)  # once for both passes
    tracks = [track_corners(grey0, grey1, smoothing=sigma, **options) for sigma in track_smoothings(smoothing)]
    poses, best = tracked_poses(tracks, K, threshold_px)
    return poses[best]


def track_smoothings(smoothing: float = SMOOTHED_PASS_SIGMA) -> tuple[float, ...]:
    """The Gaussians (pixels) of :func:`tracked_pose`'s passes: none, then ``smoothing`` if above 0."""
    return (0.0, smoothing) if smoothing > 0 else (0.0,)


def tracked_poses(tracks: list[tuple[np.ndarray, np.ndarray]], K,
                  threshold_px: float = 1.0) -> tuple[list[FivePointPose], int]:
    """Each set of tracks' pose (:func:`pose_from_matches`), and which of them to take: of the
    reliable ones (all that have a pose, where none is), the one with the lowest
    :func:`selection_cost` for tracks over all the sets' matches together.

    Args:
        tracks: the sets, ``(points0, points1)`` each; K, threshold_px: as in :func:`pose_from_matches`.

    Returns:
        ``(poses, best)``: one :class:`FivePointPose` per set, and the index of the one to take (0
        where none has a pose).
    """
    poses = [pose_from_matches(p0, p1, K, threshold_px, matcher="tracks") for p0, p1 in tracks]
    # a reliable pass before one that is not (smoothing can leave too few tracks to trust)
    found = [i for i, p in enumerate(poses) if p.reliable] or [i for i, p in enumerate(poses) if p.pose is not None]
    if len(found) < 2:
        return poses, (found[0] if found else 0)
    union0, union1 = np.concatenate([t[0] for t in tracks]), np.concatenate([t[1] for t in tracks])
    return poses, min(found, key=lambda i: selection_cost(union0, union1, _essential(poses[i].pose), K,
                                                          threshold_px, "tracks"))


def rotation_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle in degrees of the rotation between two ``[4, 4]`` (or ``[3, 3]``) poses' rotations."""
    d = np.eye(4)
    d[:3, :3] = np.asarray(a)[:3, :3].T @ np.asarray(b)[:3, :3]
    # the geodesic angle by atan2 (geometry.rotation_angle): acos of the trace loses small angles
    return math.degrees(float(rotation_angle(torch.from_numpy(d))))


def direction_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle in degrees between two poses' translation directions (NaN where one is zero)."""
    u, v = a[:3, 3], b[:3, 3]
    if np.linalg.norm(u) < 1e-12 or np.linalg.norm(v) < 1e-12:
        return math.nan
    return math.degrees(math.atan2(np.linalg.norm(np.cross(u, v)), float(u @ v)))


def reference_agreement(images: torch.Tensor, K, poses: dict[str, torch.Tensor], keyframe: int = 0,
                        **options) -> list[dict]:
    """How far each set of predicted poses lies from the classical reference, per keyframe-to-neighbour pair.

    Args:
        images: ``[N, 3, H, W]`` in [0, 255] (the frames at the size ``K`` is for; larger is better).
        K: ``(fx, fy, cx, cy)`` for ``images``.
        poses: name -> ``[N, 4, 4]`` world-to-camera poses of the same frames (any translation unit).
        keyframe: the reference frame; options: passed to :func:`five_point_pose`.

    Returns:
        One row per neighbour: ``frame``, ``inliers``, ``inlier_ratio``, ``reliable``,
        ``reference_rotation_deg`` (so the identity poses' error) and, per name,
        ``{name}_rot_deg`` / ``{name}_dir_deg`` against the reference.
    """
    if images.dim() != 4 or images.shape[1] != 3:
        raise ValueError(f"images: expected [N, 3, H, W], got shape {list(images.shape)}")
    n = images.shape[0]
    for name, g in poses.items():
        if tuple(g.shape) != (n, 4, 4):
            raise ValueError(f"poses[{name!r}]: expected [{n}, 4, 4] for {n} frames, got shape {list(g.shape)}")
    rows = []
    for j in range(n):
        if j == keyframe:
            continue
        ref = five_point_pose(images[keyframe], images[j], K, **options)
        row = {"frame": j, "inliers": ref.inliers, "inlier_ratio": ref.inlier_ratio, "reliable": ref.reliable,
               "reference_rotation_deg": math.nan if ref.pose is None else rotation_deg(np.eye(4), ref.pose)}
        for name, g in poses.items():
            gd = g.detach().cpu().double().numpy()
            rel = gd[j] @ np.linalg.inv(gd[keyframe])
            row[f"{name}_rot_deg"] = math.nan if ref.pose is None else rotation_deg(rel, ref.pose)
            row[f"{name}_dir_deg"] = math.nan if ref.pose is None else direction_deg(rel, ref.pose)
        rows.append(row)
    return rows
