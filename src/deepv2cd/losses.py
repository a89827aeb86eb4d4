"""Training losses (DESIGN.md section 5.1, the paper's "Losses" section), one function each.

Depth-like arguments are in the networks' internal unit (``metres * depth_scale``) unless a
docstring says otherwise, so that the paper's constants keep their meaning. Every loss returns a
scalar tensor and is finite when its mask is empty (it is then zero).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from ._checks import check_shape
from .geometry import induced_flow, project, relative_pose, rotation_angle, se3_inverse

# DeepV2D clips per-pixel flow errors (pixels) so that a few wild pixels do not dominate.
MAX_FLOW_ERROR = 100.0


def masked_mean(values: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of ``values`` over ``mask`` (broadcast), 0 when the mask is empty."""
    if mask is None:
        return values.mean()
    mask = mask.to(values.dtype).expand_as(values)
    return (values * mask).sum() / mask.sum().clamp_min(1.0)


# --- depth ----------------------------------------------------------------------------------------


def depth_l1(pred: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """``L1 = mean |Z - Z*|`` over pixels with ground truth (``valid``, default ``gt > 0``).

    Args:
        pred, gt: ``[B, H, W]``.
        valid: ``[B, H, W]`` bool.

    Example:
        >>> depth_l1(torch.tensor([[[1.0, 2.0]]]), torch.tensor([[[2.0, 0.0]]]))
        tensor(1.)
    """
    check_shape("pred", pred, ["B", "H", "W"])
    check_shape("gt", gt, list(pred.shape))
    valid = gt > 0 if valid is None else valid
    return masked_mean((pred - gt).abs(), valid)


def _gradients(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Forward differences ``x[.., :, 1:] - x[.., :, :-1]`` and ``x[.., 1:, :] - x[.., :-1, :]``."""
    return x[..., :, 1:] - x[..., :, :-1], x[..., 1:, :] - x[..., :-1, :]


def smoothness(depth: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """First-order smoothness ``mean_M (|dx Z| + |dy Z|)`` on the pixels of ``mask``.

    In the supervised loss ``mask`` is the set of pixels **without** ground truth, where nothing
    else constrains the depth. A pixel pair counts when both its pixels are in the mask.

    Args:
        depth: ``[B, H, W]``; mask: ``[B, H, W]`` bool (None = all pixels).
    """
    check_shape("depth", depth, ["B", "H", "W"])
    dx, dy = _gradients(depth)
    if mask is None:
        return dx.abs().mean() + dy.abs().mean()
    mx = mask[..., :, 1:] & mask[..., :, :-1]
    my = mask[..., 1:, :] & mask[..., :-1, :]
    return masked_mean(dx.abs(), mx) + masked_mean(dy.abs(), my)


def edge_aware_smoothness(depth: torch.Tensor, image: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Edge-aware smoothness ``|dx Z| exp(-|dx I|) + |dy Z| exp(-|dy I|)`` (Godard et al.).

    Depth edges are allowed where the image has edges. The image gradient is the mean over colour
    channels of an image scaled to [0, 1].

    Args:
        depth: ``[B, H, W]``.
        image: ``[B, 3, H, W]`` in [0, 255].
        mask: ``[B, H, W]`` bool, pixels the loss applies to (None = all).
    """
    check_shape("depth", depth, ["B", "H", "W"])
    check_shape("image", image, [depth.shape[0], "C", depth.shape[1], depth.shape[2]])
    dzx, dzy = _gradients(depth)
    dix, diy = _gradients(image / 255.0)
    wx = torch.exp(-dix.abs().mean(1))
    wy = torch.exp(-diy.abs().mean(1))
    if mask is None:
        return (dzx.abs() * wx).mean() + (dzy.abs() * wy).mean()
    mx = mask[..., :, 1:] & mask[..., :, :-1]
    my = mask[..., 1:, :] & mask[..., :-1, :]
    return masked_mean(dzx.abs() * wx, mx) + masked_mean(dzy.abs() * wy, my)


def target_distribution(hypotheses: torch.Tensor, gt: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """Unimodal target ``P*(z_d) = softmax_d(-|z_d - Z*| / sigma)`` (the paper's eq. for P*).

    Args:
        hypotheses: ``[D]`` depth hypotheses.
        gt: ``[B, H, W]`` ground-truth depth.
        sigma: ``[B, H, W]`` predicted uncertainty (gradient flows into it).

    Returns:
        ``[B, D, H, W]``.
    """
    dist = (hypotheses.view(1, -1, 1, 1) - gt[:, None]).abs()
    return torch.softmax(-dist / sigma[:, None], dim=1)


def depth_focal_loss(
    logits: torch.Tensor,
    hypotheses: torch.Tensor,
    gt: torch.Tensor,
    sigma: torch.Tensor,
    valid: torch.Tensor | None = None,
    delta: float = 2.0,
    form: str = "acfnet",
    min_complement: float = 1e-3,
) -> torch.Tensor:
    """Depth focal loss (Zhang et al. 2020, "AcfNet"): trains the depth volume and the uncertainty.

    ``acfnet`` (default):  ``-sum_d (1 - P*(z_d))^(-delta) P*(z_d) log P(z_d)``
    ``typeset``:           ``-sum_d (1 - P*(z_d))^(-delta) P(z_d) log P*(z_d)`` (the paper's printed
    formula, with P and P* swapped), then the mean over pixels with ground truth.

    ``P = softmax(logits)`` is the predicted probability volume and ``P*`` the target built with the
    predicted ``sigma`` (:func:`target_distribution`), so the gradient reaches sigma through P*.
    ``1 - P*`` is clamped below at ``min_complement`` so that the focal weight stays finite when the
    target collapses onto one hypothesis.

    Args:
        logits: ``[B, D, H, W]``; hypotheses: ``[D]``; gt, sigma: ``[B, H, W]``;
        valid: ``[B, H, W]`` bool (default ``gt > 0``).
    """
    check_shape("logits", logits, ["B", "D", "H", "W"])
    check_shape("hypotheses", hypotheses, [logits.shape[1]])
    check_shape("gt", gt, [logits.shape[0], logits.shape[2], logits.shape[3]])
    check_shape("sigma", sigma, list(gt.shape))
    if form not in ("acfnet", "typeset"):
        raise ValueError(f"form: expected 'acfnet' or 'typeset', got {form!r}")
    valid = gt > 0 if valid is None else valid
    target = target_distribution(hypotheses, gt, sigma)
    weight = (1.0 - target).clamp_min(min_complement).pow(-delta)
    log_p = torch.log_softmax(logits, dim=1)
    if form == "acfnet":
        per_pixel = -(weight * target * log_p).sum(1)
    else:
        p = log_p.exp()
        per_pixel = -(weight * p * torch.log(target.clamp_min(1e-12))).sum(1)
    return masked_mean(per_pixel, valid)


# --- motion ---------------------------------------------------------------------------------------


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
    from .geometry import reproject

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
    from .geometry import backproject, transform_points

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


def photometric_error(target: torch.Tensor, warped: torch.Tensor, alpha: float = 0.85) -> torch.Tensor:
    """Per-pixel ``alpha (1 - SSIM) / 2 + (1 - alpha) |I - I'|`` with a 3x3 SSIM (kornia).

    Args:
        target, warped: ``[B, 3, H, W]`` in [0, 255].

    Returns:
        ``[B, H, W]``.
    """
    from kornia.metrics import ssim

    a, b = target / 255.0, warped / 255.0
    s = ssim(a, b, window_size=3, padding="same").mean(1)
    l1 = (a - b).abs().mean(1)
    return alpha * (1 - s) / 2 + (1 - alpha) * l1


def photometric_loss(target: torch.Tensor, warped: Sequence[torch.Tensor], valid: Sequence[torch.Tensor],
                     alpha: float = 0.85) -> torch.Tensor:
    """``L_photo`` with Monodepth2's minimum fusion: per pixel, the smallest error over the views.

    A view whose warp is invalid at a pixel does not compete there; pixels no view sees are ignored.

    Args:
        target: ``[B, 3, H, W]`` keyframe.
        warped: views warped into the keyframe, each ``[B, 3, H, W]``.
        valid: their validity masks, each ``[B, H, W]`` bool.
    """
    if len(warped) == 0 or len(warped) != len(valid):
        raise ValueError(f"warped, valid: expected the same non-zero number of views, got {len(warped)}, {len(valid)}")
    errors = torch.stack([photometric_error(target, w, alpha) for w in warped], dim=1)
    masks = torch.stack(list(valid), dim=1)
    errors = torch.where(masks, errors, torch.full_like(errors, float("inf")))
    best = errors.min(dim=1).values
    seen = masks.any(dim=1)
    return masked_mean(torch.where(seen, best, torch.zeros_like(best)), seen)


# --- sequences and totals -------------------------------------------------------------------------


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


def fill_depth(depth: torch.Tensor, iterations: int = 64, far: float | None = None) -> torch.Tensor:
    """Fill the holes (zeros) of a sparse depth map from their nearest valid neighbours.

    Each iteration gives every empty pixel the mean of its valid 3x3 neighbours; pixels still empty
    after ``iterations`` (sky, regions far from any return) get ``far`` (default: the map's
    maximum). This is the "interpolated ground-truth depth" the motion network is trained on.

    Args:
        depth: ``[B, H, W]``, 0 = no value.

    Returns:
        ``[B, H, W]`` without zeros (where the map had any value at all).
    """
    check_shape("depth", depth, ["B", "H", "W"])
    z = depth[:, None]
    valid = (z > 0).to(z.dtype)
    ones = torch.ones(1, 1, 3, 3, dtype=z.dtype, device=z.device)
    for _ in range(iterations):
        if bool(valid.all()):
            break
        total = F.conv2d(z * valid, ones, padding=1)
        count = F.conv2d(valid, ones, padding=1)
        grown = (count > 0) & (valid == 0)
        z = torch.where(grown, total / count.clamp_min(1.0), z)
        valid = torch.where(grown, torch.ones_like(valid), valid)
    fill = depth.amax(dim=(1, 2), keepdim=True)[:, None] if far is None else torch.full_like(z, far)
    return torch.where(valid > 0, z, fill.expand_as(z))[:, 0]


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
    from .geometry import warp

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
