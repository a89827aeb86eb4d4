"""The pose graph that fuses lidar registrations: exact motions, a biased chain, a failed registration."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from deepv2cd.data.lidar_odometry import RegistrationConfig
from deepv2cd.data.pose_graph import fuse_motions
from deepv2cd.io.poses import rigid_inverse

needs_gtsam = pytest.mark.skipif(importlib.util.find_spec("gtsam") is None,
                                 reason="the pose graph needs gtsam (pip install 'deepv2cd[lidar]')")


def _pose(yaw_deg: float, t) -> np.ndarray:
    a = np.radians(yaw_deg)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
    T[:3, 3] = t
    return T


def creeping_drive(frames: int = 20) -> np.ndarray:
    """Velodyne poses of a car creeping 10 cm a frame (x forward) through a gentle bend."""
    poses = [np.eye(4)]
    for k in range(frames - 1):
        poses.append(poses[-1] @ _pose(0.2, (0.10 + 0.002 * k, 0.0, 0.0)))
    return np.stack(poses)


def measured(truth: np.ndarray, i: int, j: int, side_m: float = 0.0) -> np.ndarray:
    """The true motion from pose i to pose j, off by ``side_m`` sideways (y), as a registration is."""
    return rigid_inverse(truth[i]) @ truth[j] @ _pose(0.0, (0.0, side_m, 0.0))


def step_directions_deg(poses: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Angle between each estimated and true step's translation."""
    est = np.stack([rigid_inverse(a) @ b for a, b in zip(poses[:-1], poses[1:])])[:, :3, 3]
    ref = np.stack([rigid_inverse(a) @ b for a, b in zip(truth[:-1], truth[1:])])[:, :3, 3]
    cos = np.sum(est * ref, 1) / (np.linalg.norm(est, axis=1) * np.linalg.norm(ref, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


@needs_gtsam
def test_exact_motions_give_the_exact_trajectory_from_a_poor_start():
    truth = creeping_drive(8)
    edges = [(i, j, measured(truth, i, j)) for i in range(8) for j in range(i + 1, min(i + 4, 8))]
    start = truth @ _pose(1.0, (0.05, -0.03, 0.02))  # every pose off by a degree and centimetres
    start[0] = truth[0]
    fused = fuse_motions(start, edges)
    np.testing.assert_allclose(fused, truth, atol=1e-7)


@needs_gtsam
def test_longer_steps_average_out_the_millimetres_every_registration_is_off_by():
    """A registration off by the same 3 mm sideways whatever its step turns every 10 cm step of the
    chain by 1.2-1.7 degrees; the same error over 2-8 frames is a smaller share of the step, and the
    fused trajectory turns them by less than a third of that."""
    truth = creeping_drive()
    n = len(truth)
    chain_edges = [(k, k + 1, measured(truth, k, k + 1, 0.003)) for k in range(n - 1)]
    chain = [np.eye(4)]
    for _, _, M in chain_edges:
        chain.append(chain[-1] @ M)
    chain = np.stack(chain)
    hops = [(k, j, measured(truth, k, j, 0.003)) for k in range(n - 2) for j in range(k + 2, min(k + 8, n - 1) + 1)]
    fused = fuse_motions(chain, chain_edges + hops)
    chain_error, fused_error = step_directions_deg(chain, truth).mean(), step_directions_deg(fused, truth).mean()
    assert 1.3 < chain_error < 1.8, chain_error
    assert fused_error < chain_error / 3, (fused_error, chain_error)


@needs_gtsam
def test_a_registration_gone_wrong_does_not_pull_the_trajectory():
    truth = creeping_drive(12)
    edges = [(i, j, measured(truth, i, j)) for i in range(12) for j in range(i + 1, min(i + 5, 12))]
    edges.append((3, 6, measured(truth, 3, 6, 0.8)))  # a truck filled both scans: 80 cm off
    fused = fuse_motions(truth.copy(), edges)
    errors = np.linalg.norm(fused[:, :3, 3] - truth[:, :3, 3], axis=1)
    assert errors.max() < 0.005, errors  # least squares would move poses 3-6 by several centimetres


def test_bad_edges_and_settings_are_one_clear_error():
    truth = creeping_drive(4)
    with pytest.raises(ValueError, match=r"\(2, 9\) does not join"):
        fuse_motions(truth, [(0, 1, np.eye(4)), (2, 9, np.eye(4))])
    with pytest.raises(ValueError, match="pose 3 is not joined to pose 0"):
        fuse_motions(truth, [(0, 1, np.eye(4)), (1, 2, np.eye(4))])
    with pytest.raises(ValueError, match="pose 2 is not joined to pose 0"):  # two pieces: no one solution
        fuse_motions(truth, [(0, 1, np.eye(4)), (2, 3, np.eye(4))])
    with pytest.raises(ValueError, match="expected \\[N, 4, 4\\]"):
        fuse_motions(np.eye(4), [])
    with pytest.raises(ValueError, match="hops: expected a whole number >= 1"):
        RegistrationConfig(hops=0)
