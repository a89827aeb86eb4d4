"""Trajectory ATE / RPE (evo) against closed forms."""

import math

import numpy as np
import pytest

from deepv2cd.io.poses import rigid_inverse

pytest.importorskip("evo", reason="trajectory errors need evo (pip install 'deepv2cd[lidar]')")

from deepv2cd.eval.trajectory import trajectory_errors  # noqa: E402


def _rot(axis: int, deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(4)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def hand_held(frames: int = 20) -> np.ndarray:
    """World-to-camera poses of a camera walking a curve and turning."""
    poses = []
    for k in range(frames):
        c2w = _rot(1, 4.0 * k) @ _rot(0, 2.0 * math.sin(k))
        c2w[:3, 3] = [0.1 * k, 0.02 * k**1.5, 0.3 * math.sin(0.3 * k)]
        poses.append(rigid_inverse(c2w))
    return np.stack(poses)


def test_a_trajectory_in_another_frame_and_scale_has_no_error():
    ref = hand_held()
    other = np.eye(4)
    other[:3, :3] = _rot(2, 30.0)[:3, :3]
    other[:3, 3] = [1.0, -2.0, 0.5]
    est = ref @ rigid_inverse(other)  # another world frame
    est[:, :3, 3] *= 0.5               # and half the scale
    e = trajectory_errors(est, ref)
    assert e["alignment"] == "sim3" and e["ate_scale"] == pytest.approx(2.0, rel=1e-6)
    assert e["ate_m"] < 1e-6 and e["rpe_m"] < 1e-6 and e["rpe_deg"] < 1e-6


def test_one_turn_too_many_shows_in_the_rotational_rpe_only():
    ref = hand_held()
    est = ref.copy()
    theta, k = 3.0, 8
    est[k] = _rot(0, theta) @ est[k]  # camera k turned about its own centre: two frame pairs off by theta
    e = trajectory_errors(est, ref)
    assert e["ate_m"] < 1e-6  # the centres did not move
    assert e["rpe_deg"] == pytest.approx(theta * math.sqrt(2 / (len(ref) - 1)), rel=1e-6)
    # identity poses: the RMSE of the true frame-to-frame rotations
    steps = [math.degrees(math.acos(np.clip((np.trace((ref[j] @ rigid_inverse(ref[j - 1]))[:3, :3]) - 1) / 2, -1, 1)))
             for j in range(1, len(ref))]
    assert e["identity_rpe_deg"] == pytest.approx(math.sqrt(np.mean(np.square(steps))), rel=1e-6)


def test_a_straight_line_falls_back_to_origin_alignment_and_bad_shapes_fail():
    ref = np.tile(np.eye(4), (6, 1, 1))
    ref[:, 2, 3] = -np.arange(6) * 0.2  # walking straight ahead
    est = ref.copy()
    est[:, 2, 3] *= 3.0
    e = trajectory_errors(est, ref)
    assert e["alignment"] == "origin" and e["ate_scale"] == pytest.approx(1 / 3) and e["ate_m"] < 1e-9
    with pytest.raises(ValueError, match="two \\[F, 4, 4\\] trajectories"):
        trajectory_errors(est[:3], ref)
    with pytest.raises(ValueError, match="no frame pairs"):
        trajectory_errors(est[:1], ref[:1])


def test_poses_chained_in_float32_are_scored_as_the_exact_ones():
    ref = hand_held(60)
    steps = ref[1:] @ rigid_inverse(ref[:-1])
    chained = [np.eye(4, dtype=np.float32)]
    for step in steps.astype(np.float32):  # as a trajectory joined window by window in float32
        chained.append(step @ chained[-1])
    chained = np.stack(chained)
    drift = np.abs(chained[:, :3, :3] @ chained[:, :3, :3].transpose(0, 2, 1) - np.eye(3)).max()
    assert drift > 1e-7  # evo refuses rotations this far from orthonormal
    e = trajectory_errors(chained, ref)
    assert e["ate_m"] < 1e-4 and e["rpe_deg"] < 1e-3
    with pytest.raises(ValueError, match="NaN"):
        trajectory_errors(np.where(np.eye(4) > 0, np.nan, chained), ref)
