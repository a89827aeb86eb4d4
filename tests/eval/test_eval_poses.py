"""Pose errors on known perturbations: rotation angle, translation direction, scale alignment."""

import math

import numpy as np
import pytest
import torch

from deepv2cd.eval import pose_errors, pose_metrics
from deepv2cd.geometry import se3_exp, so3_exp


def _trajectory(n=5):
    """World-to-camera poses of a camera driving forward 1 m per frame with a small yaw."""
    xi = torch.zeros(n, 6, dtype=torch.float64)
    xi[:, 2] = -torch.arange(n, dtype=torch.float64)          # forward motion
    xi[:, 4] = 0.02 * torch.arange(n, dtype=torch.float64)    # yaw
    return se3_exp(xi)


def test_perfect_prediction_up_to_scale_and_world_frame():
    gt = _trajectory()
    # The model returns poses relative to its keyframe (identity there), in another unit of length.
    rel = gt @ torch.linalg.inv(gt[:1])
    pred = rel.clone()
    pred[:, :3, 3] *= 0.1
    e = pose_errors(pred, gt)
    assert e["rot_deg"].abs().max() < 1e-6
    assert e["trans_dir_deg"].abs().max() < 1e-5
    assert e["trans_m"].abs().max() < 1e-9
    assert float(e["scale"][0]) == pytest.approx(10.0)


def test_known_rotation_and_direction_errors():
    gt = _trajectory(3)
    rel = gt @ torch.linalg.inv(gt[:1])
    pred = rel.clone()
    # Frame 1: rotate by an extra 3 degrees about x; frame 2: turn its translation by 10 degrees.
    extra = so3_exp(torch.tensor([math.radians(3.0), 0.0, 0.0], dtype=torch.float64))
    pred[1, :3, :3] = extra @ rel[1, :3, :3]
    turn = so3_exp(torch.tensor([0.0, math.radians(10.0), 0.0], dtype=torch.float64))
    pred[2, :3, 3] = turn @ rel[2, :3, 3]
    e = pose_errors(pred[None], gt[None])
    assert float(e["rot_deg"][0, 0]) == pytest.approx(3.0, abs=1e-9)
    assert float(e["rot_deg"][0, 1]) == pytest.approx(0.0, abs=1e-6)
    assert float(e["trans_dir_deg"][0, 0]) == pytest.approx(0.0, abs=1e-6)
    assert float(e["trans_dir_deg"][0, 1]) == pytest.approx(10.0, abs=1e-9)
    # Scale-aligned translation error against a least-squares reference in numpy.
    tg = np.stack([rel[j, :3, 3].numpy() for j in (1, 2)])
    tp = np.stack([pred[j, :3, 3].numpy() for j in (1, 2)])
    s = np.sum(tg * tp) / np.sum(tp * tp)
    np.testing.assert_allclose(e["trans_m"][0].numpy(), np.linalg.norm(tg - s * tp, axis=1), rtol=1e-12)
    # identity poses: their rotation error is the angle of the true motion itself
    identity = pose_errors(torch.eye(4, dtype=torch.float64).repeat(1, 3, 1, 1), gt[None])
    np.testing.assert_allclose(e["identity_rot_deg"].numpy(), identity["rot_deg"].numpy(), atol=1e-9)
    m = pose_metrics(pred[None], gt[None])
    assert m["frames"] == 2
    assert m["rot_deg"] == pytest.approx(1.5, abs=1e-6)
    assert m["per_frame"]["trans_dir_deg"][1] == pytest.approx(10.0, abs=1e-9)


def test_static_camera_has_no_direction():
    gt = torch.eye(4, dtype=torch.float64).repeat(1, 3, 1, 1)
    pred = gt.clone()
    pred[0, 1, 0, 3] = 0.5
    e = pose_errors(pred, gt)
    assert torch.isnan(e["trans_dir_deg"]).all()
    assert math.isnan(pose_metrics(pred, gt)["trans_dir_deg"])
    with pytest.raises(ValueError, match="gt_poses"):
        pose_errors(pred, gt[:, :2])


def test_errors_by_turn_split_the_frames_by_the_true_rotation():
    """_trajectory turns 0.02 rad (1.15 degrees) a frame: frame 1 turns under 2 degrees from the
    keyframe, frames 2-4 between 2 and 5; each bin averages its own frames' errors."""
    from deepv2cd.eval.poses import summarize_pose_errors
    from deepv2cd.eval.report import turn_table

    gt = _trajectory(5)
    rel = gt @ torch.linalg.inv(gt[:1])
    pred = rel.clone()
    for j, extra_deg in ((1, 1.0), (2, 3.0), (3, 0.0), (4, 2.0)):
        extra = so3_exp(torch.tensor([math.radians(extra_deg), 0.0, 0.0], dtype=torch.float64))
        pred[j, :3, :3] = extra @ rel[j, :3, :3]
    m = summarize_pose_errors([pose_errors(pred[None], gt[None])])
    turns = [math.degrees(0.02 * j) for j in range(1, 5)]
    assert list(m["by_turn"]) == ["0-2", "2-5"]
    low, mid = m["by_turn"]["0-2"], m["by_turn"]["2-5"]
    assert (low["frames"], mid["frames"]) == (1, 3)
    assert low["rot_deg"] == pytest.approx(1.0, abs=1e-6) and mid["rot_deg"] == pytest.approx(5.0 / 3.0, abs=1e-6)
    assert low["identity_rot_deg"] == pytest.approx(turns[0], abs=1e-9)
    assert mid["identity_rot_deg"] == pytest.approx(np.mean(turns[1:]), abs=1e-9)
    headers, rows = turn_table({"poses": m})
    assert [r[0] for r in rows] == ["0-2", "2-5"] and "frames" in headers
    assert turn_table({"poses": {"by_turn": {"0-2": low}}}) is None  # one bin: the main table says it all


def test_five_point_shares_count_the_neighbours_and_the_tracked_ones():
    from deepv2cd.eval.poses import five_point_shares
    from deepv2cd.eval.report import protocol_summary

    rows = [{"used": True, "matcher": "sift"}, {"used": True, "matcher": "tracks"},
            {"used": False, "matcher": "tracks"}, {"used": False, "matcher": "sift"}]
    shares = five_point_shares(rows)
    assert shares == {"five_point_share": 0.5, "tracked_share": 0.25}
    assert five_point_shares([]) == {"five_point_share": None, "tracked_share": None}
    line = protocol_summary({"protocol": {"name": "tum-rgbd", **shares}, "count": 4})
    assert "five-point poses for 50 % of neighbours (25 % from tracked corners)" in line
    assert "tracked" not in protocol_summary({"protocol": {"name": "x", "five_point_share": 0.5, "tracked_share": 0.0}})
