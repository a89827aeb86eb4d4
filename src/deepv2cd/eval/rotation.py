"""The rotation of a camera that turns on the spot, from matched pixels.

Where a camera hardly moves, the five-point solver has a translation to spare and spends it on the
noise: on a hand-held SynthRoom camera held still (1-5 mm steps, turns of 0.1-0.6 degrees) its
rotations from tracked corners were 0.03-0.20 degrees off. A pure turn maps every pixel by one
homography, ``x1 ~ K R K^-1 x0``, and three parameters fit it: the same tracks give rotations
0.02-0.09 degrees off, and move the pixels onto their matches to 0.17-0.29 px (median), where a
step of 2-10 cm leaves 1-5 px. :func:`rotation_between` fits it; the residual says whether the pair
is one (:func:`deepv2cd.models.five_point.five_point_poses` takes it under
:data:`~deepv2cd.models.five_point.MIN_TRANSLATION_FLOW_PX`).
"""

from __future__ import annotations

import numpy as np

from .classical import _camera_matrix

# Cauchy's weight 1 / (1 + (e / scale)^2) at this scale (pixels) for the reweighted fits: matches on
# something that moves, or off by a pixel or more, hardly count.
ROTATION_FIT_SCALE_PX = 0.5
ROTATION_FIT_ITERATIONS = 5


def _bearings(points: np.ndarray, K_inv: np.ndarray) -> np.ndarray:
    rays = np.c_[points, np.ones(len(points))] @ K_inv.T
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def _kabsch(a: np.ndarray, b: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The rotation R minimising ``sum w |b - R a|^2`` over unit vectors (orthogonal Procrustes)."""
    U, _, Vt = np.linalg.svd((b * weights[:, None]).T @ a)
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


def rotation_between(points0: np.ndarray, points1: np.ndarray, K, scale_px: float = ROTATION_FIT_SCALE_PX,
                     iterations: int = ROTATION_FIT_ITERATIONS) -> tuple[np.ndarray, np.ndarray]:
    """The turn on the spot that best moves pixels ``points0`` onto ``points1``, and how far each lands.

    Orthogonal Procrustes on the matches' unit rays (Kabsch's SVD), refitted ``iterations`` times
    with each match weighed by Cauchy's weight of its reprojection error at ``scale_px``.

    Args:
        points0, points1: ``[M, 2]`` pixel coordinates (x, y) of the same points in two frames (M >= 3).
        K: ``(fx, fy, cx, cy)`` or ``[3, 3]`` for both frames.

    Returns:
        ``(R [3, 3], errors [M])``: the rotation mapping the first camera's rays into the second's
        (``x1 = R x0``, the rotation of the project's relative poses), and each match's distance in
        pixels from where ``K R K^-1`` moves its first point (infinite behind the camera).

    Example:
        >>> Km = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
        >>> c, s = np.cos(np.radians(3.0)), np.sin(np.radians(3.0))
        >>> turn = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])   # 3 degrees about y
        >>> p0 = np.array([[100.0, 80.0], [500.0, 120.0], [320.0, 400.0], [200.0, 300.0]])
        >>> q = np.c_[p0, np.ones(4)] @ (Km @ turn @ np.linalg.inv(Km)).T
        >>> R, e = rotation_between(p0, q[:, :2] / q[:, 2:], Km)
        >>> bool(np.allclose(R, turn)), bool(e.max() < 1e-9)
        (True, True)
    """
    p0, p1 = np.asarray(points0, np.float64).reshape(-1, 2), np.asarray(points1, np.float64).reshape(-1, 2)
    if len(p0) != len(p1) or len(p0) < 3:
        raise ValueError(f"points: expected as many in each frame and at least 3, got {len(p0)} and {len(p1)}")
    Km = _camera_matrix(K)
    K_inv = np.linalg.inv(Km)
    a, b = _bearings(p0, K_inv), _bearings(p1, K_inv)
    weights = np.ones(len(p0))
    for _ in range(max(1, iterations)):
        R = _kabsch(a, b, weights)
        moved = a @ R.T @ Km.T
        ahead = moved[:, 2] > 1e-12
        errors = np.where(ahead, np.linalg.norm(moved[:, :2] / np.where(ahead, moved[:, 2], 1.0)[:, None] - p1,
                                                axis=1), np.inf)
        weights = 1.0 / (1.0 + (errors / scale_px) ** 2)
    return R, errors
