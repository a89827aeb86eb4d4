"""Camera-pose errors of a clip against ground truth, per non-key frame.

For every frame j of a clip the motion from the keyframe is compared, ``G_j = g_j inv(g_0)``
(world-to-camera poses, DESIGN.md section 2), as DeepV2D's ``compute_pose_errors`` does:

- ``rot_deg``: the geodesic angle of ``R_gt^T R_pred`` in degrees;
- ``trans_dir_deg``: the angle between the translation vectors (undefined, NaN, when either is
  shorter than 1 mm: a camera that does not move has no direction);
- ``identity_rot_deg``: the rotation of the ground-truth motion itself, which is the rotation error
  of identity poses (the baseline a method must beat on a slow drive);
- ``trans_m``: the translation error in metres after **one least-squares scale per clip**,
  ``s = sum_j <t_gt_j, t_pred_j> / sum_j |t_pred_j|^2``, ``|t_gt_j - s t_pred_j|``. A monocular
  method knows its translation only up to scale; one factor per clip (DeepV2D fits one per frame
  pair) also checks that the frames' translations agree with each other.

``by_turn`` breaks the errors down by how far the camera turns from the keyframe (the identity
poses' error): a model trained on video knows the turns it has seen, so its error grows with the
turn, and a mean over a data set hides where it breaks.
"""

from __future__ import annotations

import math

import torch

from .._checks import check_shape
from ..geometry import rotation_angle, se3_inverse

_MIN_TRANSLATION = 1e-3  # metres; below it a direction is meaningless
# degrees the camera turns from the keyframe: hand-held video at 30 Hz turns 0-2 a frame, a
# subsampled video or two photos far more
TURN_BINS_DEG = (0.0, 2.0, 5.0, 10.0, 15.0, 180.0)


def pose_errors(pred_poses: torch.Tensor, gt_poses: torch.Tensor) -> dict[str, torch.Tensor]:
    """Per-frame pose errors of the non-key frames.

    Args:
        pred_poses: ``[B, N, 4, 4]`` (or ``[N, 4, 4]``) predicted world-to-camera poses, keyframe first.
        gt_poses: same shape, ground truth.

    Returns:
        ``{"rot_deg", "trans_dir_deg", "trans_m", "identity_rot_deg"}``, each ``[B, N - 1]`` float64,
        and ``"scale"`` ``[B]`` (the per-clip least-squares factor applied to the predicted translations).

    Example:
        >>> from deepv2cd.geometry import se3_exp
        >>> gt = se3_exp(torch.tensor([[0.0] * 6, [0.0, 0.0, 1.0, 0.0, 0.1, 0.0]], dtype=torch.float64))
        >>> pred = gt.clone(); pred[1, :3, 3] *= 0.5                    # right direction, half the scale
        >>> e = pose_errors(pred, gt)
        >>> round(float(e["trans_m"][0, 0]), 9), round(float(e["trans_dir_deg"][0, 0]), 6)
        (0.0, 0.0)
    """
    if pred_poses.dim() == 3:
        pred_poses, gt_poses = pred_poses[None], gt_poses[None]
    check_shape("pred_poses", pred_poses, ["B", "N", 4, 4])
    check_shape("gt_poses", gt_poses, list(pred_poses.shape))
    if pred_poses.shape[1] < 2:
        raise ValueError(f"pred_poses: expected at least 2 frames, got {pred_poses.shape[1]}")
    pred = pred_poses.detach().to(torch.float64).cpu()
    gt = gt_poses.detach().to(torch.float64).cpu()
    rel_pred = pred[:, 1:] @ se3_inverse(pred[:, :1])
    rel_gt = gt[:, 1:] @ se3_inverse(gt[:, :1])

    rot = torch.rad2deg(rotation_angle(se3_inverse(rel_gt) @ rel_pred))

    t_pred, t_gt = rel_pred[..., :3, 3], rel_gt[..., :3, 3]
    cross = torch.linalg.cross(t_gt, t_pred).norm(dim=-1)
    dot = (t_gt * t_pred).sum(-1)
    direction = torch.rad2deg(torch.atan2(cross, dot))
    # The predicted translation's scale is arbitrary, so only an exactly zero one has no direction.
    moving = (t_gt.norm(dim=-1) >= _MIN_TRANSLATION) & (t_pred.norm(dim=-1) > 1e-12)
    direction = torch.where(moving, direction, torch.full_like(direction, float("nan")))

    denom = (t_pred**2).sum(dim=(-1, -2))
    scale = torch.where(denom > 0, dot.sum(-1) / denom.clamp_min(1e-300), torch.zeros_like(denom))
    trans = (t_gt - scale[:, None, None] * t_pred).norm(dim=-1)
    identity = torch.rad2deg(rotation_angle(rel_gt))
    return {"rot_deg": rot, "trans_dir_deg": direction, "trans_m": trans, "identity_rot_deg": identity, "scale": scale}


def pose_metrics(pred_poses: torch.Tensor, gt_poses: torch.Tensor) -> dict:
    """Mean pose errors over every non-key frame of every clip (NaN directions are skipped).

    Returns:
        ``{"rot_deg", "trans_dir_deg", "trans_m", "identity_rot_deg", "frames"}``, and ``"per_frame"``: the same means
        for each frame index ``1 .. N - 1`` separately.
    """
    e = pose_errors(pred_poses, gt_poses)
    return summarize_pose_errors([e])


def summarize_pose_errors(errors: list[dict[str, torch.Tensor]]) -> dict:
    """Means of several :func:`pose_errors` results (clips of the same length, or a flat mean otherwise)."""
    out: dict = {}
    keys = ("rot_deg", "trans_dir_deg", "trans_m", "identity_rot_deg")
    if not errors:
        return {**{k: float("nan") for k in keys}, "frames": 0, "per_frame": {}, "by_turn": {}}
    flat = {k: torch.cat([e[k].reshape(-1) for e in errors]) for k in keys}
    for k in keys:
        out[k] = _nanmean(flat[k])
    out["frames"] = int(sum(e["rot_deg"].numel() for e in errors))
    out["by_turn"] = turn_breakdown(flat["identity_rot_deg"], flat["rot_deg"], flat["trans_dir_deg"])
    lengths = {e["rot_deg"].shape[-1] for e in errors}
    out["per_frame"] = {}
    if len(lengths) == 1:
        for k in keys:
            stacked = torch.cat([e[k].reshape(-1, e[k].shape[-1]) for e in errors])
            out["per_frame"][k] = [_nanmean(stacked[:, j]) for j in range(stacked.shape[1])]
    return out


def turn_breakdown(identity_deg, rot_deg, trans_dir_deg=None, bins=TURN_BINS_DEG) -> dict:
    """Mean errors of the frames whose camera turns from the keyframe by ``[bins[k], bins[k + 1])``
    degrees, keyed ``"lo-hi"``; empty bins are left out.

    Example:
        >>> turn_breakdown(torch.tensor([1.0, 3.0, 4.0]), torch.tensor([0.5, 1.0, 2.0]), bins=(0, 2, 5))
        {'0-2': {'frames': 1, 'rot_deg': 0.5, 'identity_rot_deg': 1.0}, '2-5': {'frames': 2, 'rot_deg': 1.5, \
'identity_rot_deg': 3.5}}
    """
    identity = torch.as_tensor(identity_deg, dtype=torch.float64).reshape(-1)
    columns = {"rot_deg": torch.as_tensor(rot_deg, dtype=torch.float64).reshape(-1), "identity_rot_deg": identity}
    if trans_dir_deg is not None:
        columns["trans_dir_deg"] = torch.as_tensor(trans_dir_deg, dtype=torch.float64).reshape(-1)
    out = {}
    for lo, hi in zip(bins[:-1], bins[1:]):
        keep = (identity >= lo) & (identity < hi)
        if keep.any():
            out[f"{lo:g}-{hi:g}"] = {"frames": int(keep.sum()), **{k: _nanmean(v[keep]) for k, v in columns.items()}}
    return out


def _nanmean(values: torch.Tensor) -> float:
    finite = values[~torch.isnan(values)]
    return float(finite.mean()) if finite.numel() else math.nan


def five_point_shares(rows: list[dict]) -> dict:
    """The share of neighbours that took a five-point pose, and of those from tracked corners.

    ``rows``: :func:`deepv2cd.models.five_point.five_point_poses` rows of any number of clips.
    Returns ``{"five_point_share", "tracked_share"}`` over all rows (None for no rows).
    """
    if not rows:
        return {"five_point_share": None, "tracked_share": None}
    used = [r["used"] for r in rows]
    tracked = [r["used"] and r.get("matcher") == "tracks" for r in rows]
    return {"five_point_share": round(sum(used) / len(rows), 4), "tracked_share": round(sum(tracked) / len(rows), 4)}

