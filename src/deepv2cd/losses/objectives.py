"""The training objectives: sequence weighting, ``L_spvd`` (depth and motion parts) and ``L_semi``."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from ..geometry import relative_pose
from .depth import depth_focal_loss, depth_l1, edge_aware_smoothness, smoothness
from .motion import confidence_regularizer, flow_loss, residual_loss, se3_loss, target_loss
from .photometric import photometric_loss


def sequence_weights(m: int, gamma: float = 0.5) -> list[float]:
    """Weights ``gamma^(m - s)`` for ``s = 1..m``: the last prediction counts most.

    Example:
        >>> sequence_weights(3)
        [0.25, 0.5, 1.0]
    """
    if m < 1:
        raise ValueError(f"m: expected at least one prediction, got {m}")
    return [gamma ** (m - s) for s in range(1, m + 1)]


def sequence_loss(losses: Sequence[torch.Tensor], gamma: float = 0.5) -> torch.Tensor:
    """``L = sum_s gamma^(m - s) L_s`` over the intermediate predictions (paper's eq.)."""
    return sum(w * loss for w, loss in zip(sequence_weights(len(losses), gamma), losses))


@dataclass(frozen=True)
class LossWeights:
    """The paper's lambda weights.

    Supervised: ``1.0 L1 + 0.02 L_smooth + 0.002 L_focal + 1.0 L_flow``;
    semi-supervised: ``10 L_photo(depth) + 0.02 L_smooth + 10 L_photo(motion) + 1.0 L_se3``.
    ``residual`` and ``confidence`` are DeepV2D's two small motion terms.
    """

    l1: float = 1.0
    smooth: float = 0.02
    focal: float = 0.002
    flow: float = 1.0
    photo_depth: float = 10.0
    photo_motion: float = 10.0
    se3: float = 1.0
    residual: float = 0.01
    confidence: float = 0.01
    target: float = 0.0  # direct target supervision (``target_loss``), not in the paper
    gamma: float = 0.5
    focal_delta: float = 2.0
    focal_form: str = "acfnet"
    edge_aware: bool = True


# --- totals over a model's outputs ----------------------------------------------------------------


def _scalar(value) -> float:
    """A loss value as a Python float for logging (no gradient)."""
    return float(value.detach()) if isinstance(value, torch.Tensor) else float(value)


def depth_supervised_loss(
    outputs: Sequence,
    gt: torch.Tensor,
    image: torch.Tensor,
    weights: LossWeights = LossWeights(),
    focal: bool = True,
) -> tuple[torch.Tensor, dict[str, float]]:
    """The depth part of ``L_spvd``: ``l1 L1 + smooth L_smooth + focal L_focal``, sequence weighted.

    Args:
        outputs: the :class:`~deepv2cd.models.outputs.DepthOutput` of every iteration.
        gt: ``[B, H, W]`` ground truth in the internal unit (0 = none).
        image: ``[B, 3, H, W]`` keyframe in [0, 255] (edge-aware smoothness).
        focal: add the depth focal loss (needs sigma: the DeepV2cD head).

    Returns:
        The total and its parts (floats, for logging).
    """
    valid = gt > 0
    no_gt = ~valid
    depths = [d for out in outputs for d in out.depths]
    seq = sequence_weights(len(depths), weights.gamma)
    l1 = sum(w * depth_l1(d, gt, valid) for w, d in zip(seq, depths))
    if weights.edge_aware:
        smooth = sum(w * edge_aware_smoothness(d, image, no_gt) for w, d in zip(seq, depths))
    else:
        smooth = sum(w * smoothness(d, no_gt) for w, d in zip(seq, depths))
    total = weights.l1 * l1 + weights.smooth * smooth
    parts = {"depth_l1": _scalar(l1), "smooth": _scalar(smooth)}
    if focal and outputs[0].sigma is not None:
        terms = []
        for out in outputs:
            for logits in out.logits:
                terms.append(depth_focal_loss(logits, out.depth_values, gt, out.sigma, valid,
                                              delta=weights.focal_delta, form=weights.focal_form))
        focal_value = sum(w * t for w, t in zip(sequence_weights(len(terms), weights.gamma), terms))
        total = total + weights.focal * focal_value
        parts["focal"] = _scalar(focal_value)
    return total, parts


def motion_supervised_loss(
    outputs: Sequence,
    poses_gt: torch.Tensor,
    depth_low: torch.Tensor,
    weights: LossWeights = LossWeights(),
) -> tuple[torch.Tensor, dict[str, float]]:
    """The motion part of ``L_spvd``: ``flow L_flow`` over every pose set, plus DeepV2D's two terms.

    Args:
        outputs: the :class:`~deepv2cd.models.outputs.MotionOutput` of every motion-network call.
        poses_gt: ``[B, N, 4, 4]`` ground truth (internal unit).
        depth_low: ``[B, h, w]`` ground-truth (filled) keyframe depth at the motion network's 1/4
            resolution, internal unit.

    Returns:
        The total and its parts.
    """
    first = outputs[0]
    pose_sets = [p for out in outputs for p in out.poses]
    seq = sequence_weights(len(pose_sets), weights.gamma)
    flow = sum(w * flow_loss(p, poses_gt, depth_low, first.intrinsics, first.ii, first.jj)
               for w, p in zip(seq, pose_sets))
    resid_terms = [residual_loss(r, w, v) for out in outputs for r, w, v in zip(out.residuals, out.weights, out.valid)]
    logit_terms = [lg for out in outputs for lg in out.weight_logits]
    resid = sum(resid_terms) / max(len(resid_terms), 1) if resid_terms else depth_low.new_zeros(())
    conf = (sum(confidence_regularizer(lg) for lg in logit_terms) / len(logit_terms)
            if logit_terms else depth_low.new_zeros(()))
    total = weights.flow * flow + weights.residual * resid + weights.confidence * conf
    parts = {"flow": _scalar(flow), "residual": _scalar(resid), "confidence": _scalar(conf)}
    if weights.target > 0:
        target_terms = [target_loss(t, poses_gt, depth_low, out.intrinsics, out.ii, out.jj)
                        for out in outputs for t in out.targets]
        target = sum(target_terms) / len(target_terms)
        total = total + weights.target * target
        parts["target"] = _scalar(target)
    return total, parts


def semi_supervised_loss(
    images: torch.Tensor,
    intrinsics: torch.Tensor,
    depth_outputs: Sequence,
    depth_poses: torch.Tensor,
    motion_outputs: Sequence,
    poses_gt: torch.Tensor | None,
    weights: LossWeights = LossWeights(),
) -> tuple[torch.Tensor, dict[str, float]]:
    """``L_semi = photo_depth L_photo(depth) + smooth L_smooth + photo_motion L_photo(motion) + se3 L_se3``.

    ``L_photo(depth)`` warps every neighbour into the keyframe with each predicted depth and the
    poses the depth network used; ``L_photo(motion)`` does so with every predicted pose set and the
    final depth; edge-aware smoothness applies to all pixels; ``L_se3`` compares every pose set
    with the known poses (when given). All in the internal unit.

    Args:
        images: ``[B, N, 3, H, W]``; intrinsics: ``[B, 4]`` at full resolution.
        depth_outputs: DepthOutputs per iteration; depth_poses: ``[B, N, 4, 4]``.
        motion_outputs: MotionOutputs per motion call; poses_gt: ``[B, N, 4, 4]`` or None.
    """
    from ..geometry import warp

    key = images[:, 0]
    N = images.shape[1]

    def photo(depth, poses):
        warped, valid = [], []
        for j in range(1, N):
            w_, v_ = warp(images[:, j], depth, relative_pose(poses[:, 0], poses[:, j]), intrinsics)
            warped.append(w_)
            valid.append(v_)
        return photometric_loss(key, warped, valid)

    depths = [d for out in depth_outputs for d in out.depths]
    seq = sequence_weights(len(depths), weights.gamma)
    photo_d = sum(w * photo(d, depth_poses) for w, d in zip(seq, depths))
    smooth = sum(w * edge_aware_smoothness(d, key) for w, d in zip(seq, depths))
    pose_sets = [p for out in motion_outputs for p in out.poses]
    final_depth = depths[-1].detach()
    seq_m = sequence_weights(len(pose_sets), weights.gamma) if pose_sets else []
    photo_m = sum(w * photo(final_depth, p) for w, p in zip(seq_m, pose_sets)) if pose_sets else key.new_zeros(())
    se3 = (sum(w * se3_loss(p, poses_gt) for w, p in zip(seq_m, pose_sets))
           if pose_sets and poses_gt is not None else key.new_zeros(()))
    total = (weights.photo_depth * photo_d + weights.smooth * smooth + weights.photo_motion * photo_m
             + weights.se3 * se3)
    return total, {"photo_depth": _scalar(photo_d), "smooth": _scalar(smooth), "photo_motion": _scalar(photo_m),
                   "se3": _scalar(se3)}
