"""A five-point pose's metric scale from a depth map, and matches moved through a depth.

Two views fix a translation's direction only. The network's keyframe depth gives it a length: the
five-point inliers are triangulated with the unit translation (:func:`triangulate_keyframe_depth`),
and the median ratio of the network's depth to theirs is the length in metres (:func:`metric_scale`;
how far the two depths disagree beyond that one scale: :func:`depth_agreement`). A pose that fixes
no direction is held to its matches through the depth instead (:func:`reprojection_error`,
:func:`translation_flow`). Used by :mod:`deepv2cd.models.five_point`.
"""

from __future__ import annotations

import numpy as np

from ..eval.classical import _camera_matrix

# Matches whose two rays meet at less than this angle fix no depth (a pure rotation has none).
MIN_PARALLAX_DEG = 0.5
# Fewer well-conditioned matches than this: the translation keeps the network's length.
MIN_SCALE_POINTS = 10

def triangulate_keyframe_depth(points0: np.ndarray, points1: np.ndarray, pose: np.ndarray,
                               K) -> tuple[np.ndarray, np.ndarray]:
    """Depth in the first camera of matched pixels, and the angle between their two rays.

    Solves ``z1 x1 = z0 R x0 + t`` for ``z0`` in least squares (the cross product with ``x1``
    removes ``z1``): ``z0 = -((x1 x R x0) . (x1 x t)) / |x1 x R x0|^2``.

    Args:
        points0, points1: ``[M, 2]`` pixel coordinates (x, y) in each image.
        pose: ``[4, 4]`` mapping the first camera's points into the second's (``x1 = R x0 + t``).
        K: ``(fx, fy, cx, cy)`` or ``[3, 3]``, the same for both images.

    Returns:
        ``(depth [M], parallax_deg [M])``: depth in the unit of ``t`` (negative behind the
        camera), and the angle between the rays (0 where the motion gives no depth).

    Example:
        >>> g = np.eye(4); g[0, 3] = -1.0                # the second camera 1 m to the right
        >>> z, a = triangulate_keyframe_depth(np.array([[60.0, 50.0]]), np.array([[10.0, 50.0]]), g,
        ...                                   (100.0, 100.0, 60.0, 50.0))
        >>> round(float(z[0]), 6), round(float(a[0]), 2)
        (2.0, 26.57)
    """
    Ki = np.linalg.inv(_camera_matrix(K))
    x0 = np.c_[points0, np.ones(len(points0))] @ Ki.T
    x1 = np.c_[points1, np.ones(len(points1))] @ Ki.T
    R, t = np.asarray(pose)[:3, :3], np.asarray(pose)[:3, 3]
    rx0 = x0 @ R.T
    a, b = np.cross(x1, rx0), np.cross(x1, t)
    depth = -(a * b).sum(1) / np.maximum((a * a).sum(1), 1e-18)
    parallax = np.degrees(np.arctan2(np.linalg.norm(a, axis=1), (rx0 * x1).sum(1)))
    return depth, parallax


def metric_scale(points0: np.ndarray, points1: np.ndarray, pose: np.ndarray, K, depth: np.ndarray) -> float | None:
    """The length in metres of ``pose``'s unit translation: median of ``depth`` over the triangulated depth.

    Args:
        points0, points1, pose, K: as in :func:`triangulate_keyframe_depth` (``pose`` with a unit
            translation).
        depth: ``[H, W]`` the first image's depth in metres (the network's), at the points' size.

    Returns:
        The scale, or None when fewer than :data:`MIN_SCALE_POINTS` matches lie in front of the
        camera with a parallax of at least :data:`MIN_PARALLAX_DEG` (too little baseline).
    """
    return depth_agreement(points0, points1, pose, K, depth)[0]


def depth_agreement(points0: np.ndarray, points1: np.ndarray, pose: np.ndarray, K,
                    depth: np.ndarray) -> tuple[float | None, float | None]:
    """:func:`metric_scale`, and how far the depths disagree beyond that one scale.

    Returns:
        ``(scale, spread)``: the scale as :func:`metric_scale` gives it, and the median absolute
        deviation of ``log(depth / triangulated depth)`` over the same matches (0 where the two
        depths differ by one scale only; 0.5 means half the matches are off by more than a factor of
        1.65 either way). Both None where the scale is.
    """
    z, parallax = triangulate_keyframe_depth(points0, points1, pose, K)
    d = depth_at(points0, depth)
    ok = (z > 0) & (parallax >= MIN_PARALLAX_DEG) & np.isfinite(d) & (d > 0)
    if ok.sum() < MIN_SCALE_POINTS:
        return None, None
    ratio = d[ok] / z[ok]
    log_ratio = np.log(ratio)
    return float(np.median(ratio)), float(np.median(np.abs(log_ratio - np.median(log_ratio))))


def depth_at(points: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """``depth`` (``[H, W]``) at the pixels nearest ``points`` (``[M, 2]``, x, y; clipped to the map)."""
    H, W = depth.shape
    x = np.clip(np.rint(points[:, 0]).astype(int), 0, W - 1)
    return depth[np.clip(np.rint(points[:, 1]).astype(int), 0, H - 1), x]


def _project(points0: np.ndarray, pose: np.ndarray, Km: np.ndarray,
             depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where ``pose`` moves the pixels ``points0`` at ``depth``: ``(pixels [M, 2], in front [M])``."""
    X = (np.c_[points0, np.ones(len(points0))] @ np.linalg.inv(Km).T) * np.asarray(depth, np.float64)[:, None]
    seen = (X @ np.asarray(pose)[:3, :3].T + np.asarray(pose)[:3, 3]) @ Km.T
    ahead = seen[:, 2] > 1e-12
    return seen[:, :2] / np.where(ahead, seen[:, 2], 1.0)[:, None], ahead


def reprojection_error(points0: np.ndarray, points1: np.ndarray, pose: np.ndarray, K,
                       depth: np.ndarray) -> np.ndarray:
    """Pixel distance of each match's second point from its first, moved by ``pose`` at ``depth``.

    Args:
        points0, points1: ``[M, 2]`` pixel coordinates; pose: ``[4, 4]`` (``x1 = R x0 + t``, ``t``
            in the unit of ``depth``); K: ``(fx, fy, cx, cy)`` or ``[3, 3]``; depth: ``[M]`` the
            first camera's depth at ``points0``.

    Returns:
        ``[M]`` distances in pixels (infinite for points the pose moves behind the camera).

    Example:
        >>> g = np.eye(4); g[0, 3] = -1.0                       # the second camera 1 m to the right
        >>> reprojection_error(np.array([[60.0, 50.0]]), np.array([[10.0, 53.0]]), g,
        ...                    (100.0, 100.0, 60.0, 50.0), np.array([2.0]))
        array([3.])
    """
    moved, ahead = _project(points0, pose, _camera_matrix(K), depth)
    return np.where(ahead, np.linalg.norm(points1 - moved, axis=1), np.inf)


def translation_flow(points0: np.ndarray, pose: np.ndarray, K, depth: np.ndarray) -> float:
    """Median pixel displacement that ``pose``'s translation adds to its rotation's at ``points0``,
    at ``depth`` (``[M]``, the translation's unit); 0 where no point stays in front."""
    Km = _camera_matrix(K)
    turn = np.eye(4)
    turn[:3, :3] = np.asarray(pose)[:3, :3]
    (a, a_ahead), (b, b_ahead) = _project(points0, turn, Km, depth), _project(points0, pose, Km, depth)
    ok = a_ahead & b_ahead
    return float(np.median(np.linalg.norm(a[ok] - b[ok], axis=1))) if ok.any() else 0.0
