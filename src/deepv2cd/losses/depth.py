"""Depth losses: L1, smoothness (plain and edge-aware), the depth focal loss, hole filling."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from .._checks import check_shape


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
