"""Motion losses: induced-flow error, Gauss-Newton targets, DeepV2D's residual and confidence terms, SE3."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from .._checks import check_shape
from ..geometry import induced_flow, project, relative_pose, rotation_angle, se3_inverse
from .depth import masked_mean

# DeepV2D clips per-pixel flow errors (pixels) so that a few wild pixels do not dominate.
MAX_FLOW_ERROR = 100.0


def flow_loss(
    poses: torch.Tensor,
    poses_gt: torch.Tensor,
    depth: torch.Tensor,
    intrinsics: torch.Tensor,
    ii: torch.Tensor,
    jj: torch.Tensor,
    max_error: float = MAX_FLOW_ERROR,
) -> torch.Tensor:
    """``L_flow``: mean L1 between the flows induced by predicted and true poses through ``depth``.

    Per-pixel, per-coordinate errors are clipped at ``max_error`` pixels; pixels where either
    reprojection falls behind a camera or the depth is missing do not count.

    Args:
        poses, poses_gt: ``[B, N, 4, 4]`` world-to-camera.
        depth: ``[B, H, W]`` keyframe depth (ground truth or filled), same resolution as ``intrinsics``.
        intrinsics: ``[B, 4]``.
        ii, jj: ``[E]`` edges (all ``ii`` = 0 for the keyframe graph).
    """
    check_shape("poses", poses, ["B", "N", 4, 4])
    check_shape("poses_gt", poses_gt, list(poses.shape))
    total, count = depth.new_zeros(()), depth.new_zeros(())
    for i, j in zip(ii.tolist(), jj.tolist()):
        T = relative_pose(poses[:, i], poses[:, j])
        T_gt = relative_pose(poses_gt[:, i], poses_gt[:, j])
        flow = induced_flow(depth, T, intrinsics)
        flow_gt = induced_flow(depth, T_gt, intrinsics)
        valid = (depth > 0) & _in_front(depth, T, intrinsics) & _in_front(depth, T_gt, intrinsics)
        err = (flow - flow_gt).abs().clamp_max(max_error).sum(-1)
        total = total + (err * valid).sum()
        count = count + 2 * valid.sum()
    return total / count.clamp_min(1.0)


def target_loss(
    targets: torch.Tensor,
    poses_gt: torch.Tensor,
    depth: torch.Tensor,
    intrinsics: torch.Tensor,
    ii: torch.Tensor,
    jj: torch.Tensor,
    max_error: float = MAX_FLOW_ERROR,
) -> torch.Tensor:
    """Direct supervision of the Gauss-Newton targets: mean clipped L1 to the true reprojection.

    ``L_flow`` reaches the residual-flow network only through the Gauss-Newton solve, where the pose
    initialisation can absorb most of it; on a budget of a few thousand steps the network then
    learns almost no correction. This term (not in the paper; weight ``LossWeights.target``, 0 by
    default) compares each target ``x_ij + R`` with where the pixel truly lands,
    ``Psi(g*_ij, Z*)``, as optical-flow networks are trained.

    Args:
        targets: ``[B, E, h, w, 2]`` targets of one update (pixels of the 1/4 resolution).
        poses_gt: ``[B, N, 4, 4]`` world-to-camera ground truth.
        depth: ``[B, h, w]`` ground-truth (filled) keyframe depth at that resolution.
        intrinsics: ``[B, 4]`` at that resolution.
        ii, jj: ``[E]`` edges.
    """
    from ..geometry import reproject

    check_shape("targets", targets, [poses_gt.shape[0], len(ii), depth.shape[-2], depth.shape[-1], 2])
    total, count = depth.new_zeros(()), depth.new_zeros(())
    for e, (i, j) in enumerate(zip(ii.tolist(), jj.tolist())):
        true, ok = reproject(depth, relative_pose(poses_gt[:, i], poses_gt[:, j]), intrinsics, return_valid=True)
        valid = ok & (depth > 0)
        err = (targets[:, e] - true).abs().clamp_max(max_error).sum(-1)
        total = total + (err * valid).sum()
        count = count + 2 * valid.sum()
    return total / count.clamp_min(1.0)


def _in_front(depth: torch.Tensor, T: torch.Tensor, intrinsics: torch.Tensor) -> torch.Tensor:
    from ..geometry import backproject, transform_points

    _, valid = project(transform_points(T, backproject(depth, intrinsics)), intrinsics, return_valid=True)
    return valid


def residual_loss(residual: torch.Tensor, weights: torch.Tensor, valid: torch.Tensor | None = None,
                  max_error: float = MAX_FLOW_ERROR) -> torch.Tensor:
    """DeepV2D's weighted residual term: ``mean(w * clip(r)^2)`` of the Gauss-Newton residual.

    ``r`` is the distance (pixels) between the target positions and the reprojection after the
    update; with the confidences ``w`` it rewards the network for flows the poses can explain.

    Args:
        residual, weights: ``[B, E, H, W, 2]``; valid: ``[B, E, H, W]`` bool.
    """
    r = residual.clamp(-max_error, max_error)
    return masked_mean(weights * r * r, None if valid is None else valid[..., None])


def confidence_regularizer(weight_logits: torch.Tensor, k: int = 2048) -> torch.Tensor:
    """DeepV2D's term that keeps the confidences from collapsing to zero.

    For every edge and coordinate, the ``k`` largest confidence logits are pushed towards 1 with a
    binary cross-entropy, so that at least ``k`` pixels per edge keep a usable weight.

    Args:
        weight_logits: ``[B, E, H, W, 2]`` confidence logits (before the sigmoid).
        k: number of pixels per edge (clamped to ``H * W``).
    """
    flat = weight_logits.movedim(-1, 2).reshape(-1, weight_logits.shape[2] * weight_logits.shape[3])
    top = flat.topk(min(k, flat.shape[1]), dim=1).values
    return F.binary_cross_entropy_with_logits(top, torch.ones_like(top))


def se3_loss(poses: torch.Tensor, poses_gt: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
    """``L_se3 = d(t*, t) + beta d(R*, R)`` of the keyframe-relative poses, averaged over frames 1..N-1.

    ``d(t*, t)`` is the Euclidean distance of the translations and ``d(R*, R)`` the geodesic angle
    (radians) of ``R*^T R``.

    Args:
        poses, poses_gt: ``[B, N, 4, 4]`` world-to-camera.
    """
    check_shape("poses", poses, ["B", "N", 4, 4])
    check_shape("poses_gt", poses_gt, list(poses.shape))
    rel = poses[:, 1:] @ se3_inverse(poses[:, :1])
    rel_gt = poses_gt[:, 1:] @ se3_inverse(poses_gt[:, :1])
    d_t = (rel[..., :3, 3] - rel_gt[..., :3, 3]).norm(dim=-1)
    d_r = rotation_angle(se3_inverse(rel_gt) @ rel)
    return (d_t + beta * d_r).mean()


# --- photometric ----------------------------------------------------------------------------------
