"""Fuse the motions between many pairs of poses into one trajectory: a pose graph (GTSAM).

Scan-to-scan lidar odometry chains one registration per frame, and each registration's error, a
few millimetres whatever the step, stays in the chain: at the 3-20 cm steps of creeping traffic
it turns the direction of every step by 1-2 degrees. Registering each scan also to the scans a few
frames on, where the same millimetres are a smaller share of a longer step, and solving for the
trajectory that agrees best with all of them (:func:`fuse_motions`) averages that error out. A
registration that went wrong (a truck filling the view) is a large residual, which the Cauchy
kernel all but ignores.

Example:
    >>> import numpy as np
    >>> step = np.eye(4); step[0, 3] = 1.0                     # 1 m forward a frame
    >>> edges = [(0, 1, step), (1, 2, step), (0, 2, step @ step)]
    >>> round(float(fuse_motions(np.stack([np.eye(4)] * 3), edges)[2][0, 3]), 6)
    2.0
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

Edge = tuple[int, int, np.ndarray]  # (i, j, T_i_j): pose j in the frame of pose i

# The spread of one registration's error (GTSAM's sigmas: the Cauchy kernel's scale). On the shared
# real drive the forward and backward chains disagree by 0.3 cm and 0.02 degrees per pair.
MOTION_SIGMA_M = 0.01
MOTION_SIGMA_DEG = 0.05


def need_gtsam():
    try:
        import gtsam
    except ImportError:
        raise ImportError("the pose graph needs gtsam: pip install 'deepv2cd[lidar]' "
                          "(or register consecutive scans only: hops=1)") from None
    return gtsam


def _joined_to_first(n: int, edges: Sequence[Edge]) -> set[int]:
    """The poses that a chain of edges joins to pose 0 (a graph in pieces has no one solution)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rows, cols = [int(e[0]) for e in edges], [int(e[1]) for e in edges]
    _, labels = connected_components(coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)), directed=False)
    return set(np.flatnonzero(labels == labels[0]).tolist())


def fuse_motions(initial: np.ndarray, edges: Sequence[Edge], sigma_m: float = MOTION_SIGMA_M,
                 sigma_deg: float = MOTION_SIGMA_DEG) -> np.ndarray:
    """The poses ``[N, 4, 4]`` (pose k -> frame of pose 0, the first fixed) that best agree with ``edges``.

    Each edge ``(i, j, T_i_j)`` is a measured motion, pose j in the frame of pose i (``inv(X_i) X_j``);
    its residual is that of GTSAM's ``BetweenFactorPose3`` (rotation, then translation) with
    ``sigma_deg`` and ``sigma_m`` under a Cauchy kernel. Levenberg-Marquardt starts from ``initial``.

    Args:
        initial: ``[N, 4, 4]`` starting poses (the chain of consecutive motions); the first is kept.
        edges: the motions, at least one per pose after the first, all inside ``[0, N)``.
        sigma_m, sigma_deg: the spread of a measured motion's translation and rotation.

    Raises:
        ValueError: an edge outside the poses, or a pose that no chain of edges joins to the first.
    """
    initial = np.asarray(initial, dtype=np.float64)
    if initial.ndim != 3 or initial.shape[1:] != (4, 4):
        raise ValueError(f"initial: expected [N, 4, 4] poses, got shape {list(initial.shape)}")
    if sigma_m <= 0 or sigma_deg <= 0:
        raise ValueError(f"sigma_m, sigma_deg: expected positive spreads, got {sigma_m} and {sigma_deg}")
    n = len(initial)
    for i, j, _ in edges:
        if not (0 <= i < n and 0 <= j < n) or i == j:
            raise ValueError(f"edges: ({i}, {j}) does not join two of the {n} poses")
    unjoined = sorted(set(range(n)) - _joined_to_first(n, edges))
    if unjoined:
        raise ValueError(f"edges: pose {unjoined[0]} is not joined to pose 0 by any chain of edges")
    gtsam = need_gtsam()
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPose3(0, gtsam.Pose3(initial[0]), gtsam.noiseModel.Constrained.All(6)))
    sigmas = np.array([np.radians(sigma_deg)] * 3 + [sigma_m] * 3)  # GTSAM's Pose3 tangent: rotation first
    noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(1.0),
                                           gtsam.noiseModel.Diagonal.Sigmas(sigmas))
    for i, j, T in edges:
        graph.add(gtsam.BetweenFactorPose3(int(i), int(j), gtsam.Pose3(np.asarray(T, dtype=np.float64)), noise))
    values = gtsam.Values()
    for k in range(n):
        values.insert(k, gtsam.Pose3(initial[k]))
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, gtsam.LevenbergMarquardtParams()).optimize()
    return np.stack([result.atPose3(k).matrix() for k in range(n)])
