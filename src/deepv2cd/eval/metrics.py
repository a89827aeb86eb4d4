"""Depth metrics of the field: abs rel, sq rel, RMSE, RMSE log and the delta thresholds.

The formulas are those of Eigen et al. as Monodepth2 (``compute_errors``) and DeepV2D
(``compute_depth_errors``) write them, on the evaluated pixels of one image:

    abs_rel  = mean(|gt - pred| / gt)          sq_rel   = mean((gt - pred)^2 / gt)
    rmse     = sqrt(mean((gt - pred)^2))       rmse_log = sqrt(mean((log gt - log pred)^2))
    a1, a2, a3 = mean(max(gt / pred, pred / gt) < 1.25, 1.25^2, 1.25^3)

Every metric is computed per image and then averaged over images. The evaluated pixels are those
with ground truth in ``(min_depth, max_depth)``, inside the crop (:mod:`.protocols`) and inside the
caller's mask. Before the metrics the prediction is aligned to the ground truth's scale per image
(``scaling``) and clamped to ``[min_depth, max_depth]``.
"""

from __future__ import annotations

import numpy as np
import torch

from .protocols import SCALINGS, crop_mask

METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")


def as_maps(name: str, values, dtype=torch.float64) -> torch.Tensor:
    """``[H, W]`` or ``[B, H, W]`` tensor or array -> ``[B, H, W]`` tensor of ``dtype`` (CPU stays CPU)."""
    if isinstance(values, np.ndarray):
        values = torch.from_numpy(np.ascontiguousarray(values))
    if not isinstance(values, torch.Tensor):
        raise ValueError(f"{name}: expected a tensor or array of shape [B, H, W] or [H, W], "
                         f"got {type(values).__name__}")
    if values.dim() == 2:
        values = values[None]
    if values.dim() != 3:
        raise ValueError(f"{name}: expected shape [B, H, W] or [H, W], got {list(values.shape)}")
    return values.detach().to(dtype)


def median(values: torch.Tensor) -> torch.Tensor:
    """The median of a 1D tensor as numpy defines it (mean of the two middle values for even sizes).

    ``torch.median`` returns the lower middle value instead, which would shift every scale factor.

    Example:
        >>> float(median(torch.tensor([1.0, 2.0, 4.0, 10.0])))
        3.0
    """
    n = values.numel()
    if n == 0:
        return torch.tensor(float("nan"), dtype=values.dtype)
    flat = values.reshape(-1)
    if n % 2:
        return flat.kthvalue(n // 2 + 1).values
    lo = flat.kthvalue(n // 2).values
    hi = flat.kthvalue(n // 2 + 1).values
    return 0.5 * (lo + hi)


def compute_errors(gt: torch.Tensor, pred: torch.Tensor) -> dict[str, float]:
    """The seven metrics on matching 1D vectors of evaluated pixels (no masking, no scaling here).

    Example:
        >>> e = compute_errors(torch.tensor([2.0, 4.0]), torch.tensor([1.0, 4.0]))
        >>> e["abs_rel"], e["a1"]
        (0.25, 0.5)
    """
    gt = gt.to(torch.float64)
    pred = pred.to(torch.float64)
    thresh = torch.maximum(gt / pred, pred / gt)
    diff = gt - pred
    return {
        "abs_rel": float((diff.abs() / gt).mean()),
        "sq_rel": float((diff**2 / gt).mean()),
        "rmse": float(torch.sqrt((diff**2).mean())),
        "rmse_log": float(torch.sqrt(((torch.log(gt) - torch.log(pred)) ** 2).mean())),
        "a1": float((thresh < 1.25).double().mean()),
        "a2": float((thresh < 1.25**2).double().mean()),
        "a3": float((thresh < 1.25**3).double().mean()),
    }


def scale_factor(gt: torch.Tensor, pred: torch.Tensor, scaling: str) -> float:
    """The factor that aligns ``pred`` to ``gt`` (1D vectors of evaluated pixels).

    ``"median"`` / ``"median_of_ratios"``: ``median(gt / pred)`` (DeepV2D); ``"ratio_of_medians"``:
    ``median(gt) / median(pred)`` (Monodepth2, Manydepth); ``"none"``: 1.
    """
    if scaling not in SCALINGS:
        raise ValueError(f"scaling: expected one of {', '.join(SCALINGS)}, got {scaling!r}")
    if scaling == "none":
        return 1.0
    if gt.numel() == 0:
        return float("nan")
    if scaling == "ratio_of_medians":
        return float(median(gt) / median(pred))
    return float(median(gt / pred))


def evaluation_mask(gt, mask=None, min_depth: float = 1e-3, max_depth: float = 80.0,
                    crop: str | None = None) -> torch.Tensor:
    """``[B, H, W]`` bool: the pixels the metrics use.

    Ground truth strictly inside ``(min_depth, max_depth)`` (0 = none is therefore excluded), inside
    the crop, and inside ``mask`` when given.
    """
    gt = as_maps("gt", gt)
    valid = (gt > min_depth) & (gt < max_depth)
    if crop is not None:
        valid &= crop_mask(gt.shape[-2], gt.shape[-1], crop, device=gt.device)
    if mask is not None:
        m = as_maps("mask", mask, dtype=torch.bool)
        if m.shape[-2:] != gt.shape[-2:] or m.shape[0] not in (1, gt.shape[0]):
            raise ValueError(f"mask: expected shape {list(gt.shape)}, got {list(m.shape)}")
        valid &= m
    return valid


def align_prediction(pred, gt, valid, scaling: str = "median", min_depth: float = 1e-3, max_depth: float = 80.0,
                     clamp_before_scaling: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """Scale-align and clamp whole prediction maps, the step before every metric.

    Args:
        pred: ``[B, H, W]`` predicted depth (metres).
        gt: ``[B, H, W]`` ground truth (metres).
        valid: ``[B, H, W]`` bool, the evaluated pixels (:func:`evaluation_mask`); the scale is
            computed on them only.
        scaling: one of ``"median"``, ``"median_of_ratios"``, ``"ratio_of_medians"``, ``"none"``.
        clamp_before_scaling: DeepV2D's order (clamp to ``[min, max]``, then scale, no clamp after);
            by default Monodepth2's (scale, then clamp).

    Returns:
        ``(aligned [B, H, W] float64, scales [B] float64)``; the scale is NaN for an image without
        evaluated pixels.

    Example:
        >>> gt = torch.full((1, 2, 2), 10.0)
        >>> aligned, s = align_prediction(gt / 2, gt, gt > 0)
        >>> float(s[0]), float(aligned.max())
        (2.0, 10.0)
    """
    pred = as_maps("pred", pred)
    gt = as_maps("gt", gt)
    valid = as_maps("valid", valid, dtype=torch.bool)
    if pred.shape != gt.shape or valid.shape != gt.shape:
        raise ValueError(f"pred, gt, valid: expected equal shapes, got {list(pred.shape)}, {list(gt.shape)}, "
                         f"{list(valid.shape)}")
    bad = valid & ~torch.isfinite(pred)
    if bad.any():
        raise ValueError(f"pred: {int(bad.sum())} evaluated pixels are not finite (NaN or inf)")
    if clamp_before_scaling:
        pred = pred.clamp(min_depth, max_depth)
    scales = torch.empty(pred.shape[0], dtype=torch.float64)
    for b in range(pred.shape[0]):
        v = valid[b]
        scales[b] = scale_factor(gt[b][v], pred[b][v], scaling)
    safe = torch.where(torch.isfinite(scales), scales, torch.ones_like(scales)).to(pred.device)
    aligned = pred * safe[:, None, None]
    if not clamp_before_scaling:
        aligned = aligned.clamp(min_depth, max_depth)
    return aligned, scales


def mean_metrics(per_image: list[dict | None], keys=METRICS) -> dict[str, float]:
    """Average per-image metric dicts, skipping ``None`` (images without evaluated pixels).

    Every value is NaN when no image has a value.
    """
    rows = [r for r in per_image if r is not None]
    if not rows:
        return {k: float("nan") for k in keys}
    return {k: float(np.mean([r[k] for r in rows])) for k in keys}


def per_image_metrics(pred, gt, valid) -> list[dict | None]:
    """The seven metrics of each image of already aligned ``pred`` on the ``valid`` pixels."""
    pred = as_maps("pred", pred)
    gt = as_maps("gt", gt)
    valid = as_maps("valid", valid, dtype=torch.bool)
    out: list[dict | None] = []
    for b in range(gt.shape[0]):
        v = valid[b]
        out.append(compute_errors(gt[b][v], pred[b][v]) if v.any() else None)
    return out


def depth_metrics(pred, gt, mask=None, scaling: str = "median", min_depth: float = 1e-3, max_depth: float = 80.0,
                  crop: str | None = None, clamp_before_scaling: bool = False, return_scales: bool = False):
    """Abs rel, sq rel, RMSE, RMSE log, delta < 1.25, 1.25^2, 1.25^3: per image, then averaged.

    Args:
        pred: ``[B, H, W]`` or ``[H, W]`` predicted depth in metres (tensor or numpy array).
        gt: same shape, ground-truth depth in metres, 0 = no ground truth.
        mask: optional same-shape bool, pixels allowed in the evaluation (e.g. a region).
        scaling: ``"median"`` (= ``"median_of_ratios"``, DeepV2D: ``median(gt / pred)`` per image),
            ``"ratio_of_medians"`` (Monodepth2: ``median(gt) / median(pred)``) or ``"none"``.
        min_depth, max_depth: ground truth outside ``(min_depth, max_depth)`` is not evaluated;
            the prediction is clamped to ``[min_depth, max_depth]``.
        crop: ``None``, ``"garg"``, ``"eigen"`` or ``"cityscapes"`` (:func:`~.protocols.crop_bounds`).
        clamp_before_scaling: clamp first, then scale (DeepV2D's script) instead of scale, then clamp
            (Monodepth2's).
        return_scales: also return the per-image scale factors.

    Returns:
        ``{"abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"}`` (floats; images without an
        evaluated pixel are skipped, all NaN if none has one), and with ``return_scales`` a tuple
        ``(metrics, scales [B])``.

    Example:
        >>> gt = torch.tensor([[2.0, 4.0], [8.0, 0.0]])
        >>> depth_metrics(gt * 3, gt)["abs_rel"]          # median scaling removes the factor 3
        0.0
        >>> round(depth_metrics(gt * 3, gt, scaling="none", max_depth=80)["a1"], 3)
        0.0
    """
    gt_t = as_maps("gt", gt)
    pred_t = as_maps("pred", pred)
    if pred_t.shape != gt_t.shape:
        raise ValueError(f"pred: expected the shape of gt {list(gt_t.shape)}, got {list(pred_t.shape)}")
    valid = evaluation_mask(gt_t, mask, min_depth, max_depth, crop)
    aligned, scales = align_prediction(pred_t, gt_t, valid, scaling, min_depth, max_depth, clamp_before_scaling)
    metrics = mean_metrics(per_image_metrics(aligned, gt_t, valid))
    return (metrics, scales) if return_scales else metrics


def region_metrics(pred, gt, dynamic, mask=None, scaling: str = "median", min_depth: float = 1e-3,
                   max_depth: float = 80.0, crop: str | None = None, clamp_before_scaling: bool = False) -> dict:
    """Metrics on moving objects, on the static scene and on all pixels (the paper's Table 2).

    The scale of each image is fitted once on all its evaluated pixels and then applied to every
    region, so the regions differ only in which pixels are averaged. Each region is averaged over
    the images that have evaluated pixels in it.

    Args:
        pred, gt, mask, scaling, min_depth, max_depth, crop, clamp_before_scaling: as
            :func:`depth_metrics`.
        dynamic: ``[B, H, W]`` or ``[H, W]`` bool, true on moving objects (KITTI 2015 ``obj_map > 0``).

    Returns:
        ``{"dynamic" | "static" | "all": {"abs_rel", ..., "a3", "images", "pixels"}}``.

    Example:
        >>> gt = torch.full((4, 4), 10.0)
        >>> pred = gt.clone(); pred[:2] = 12.5
        >>> dyn = torch.zeros(4, 4, dtype=torch.bool); dyn[0] = True
        >>> r = region_metrics(pred, gt, dyn, scaling="none")
        >>> r["dynamic"]["abs_rel"], r["static"]["abs_rel"], r["all"]["abs_rel"]
        (0.25, 0.08333333333333333, 0.125)
    """
    gt_t = as_maps("gt", gt)
    pred_t = as_maps("pred", pred)
    dyn = as_maps("dynamic", dynamic, dtype=torch.bool)
    if pred_t.shape != gt_t.shape or dyn.shape != gt_t.shape:
        raise ValueError(f"pred, dynamic: expected the shape of gt {list(gt_t.shape)}, got {list(pred_t.shape)}, "
                         f"{list(dyn.shape)}")
    valid = evaluation_mask(gt_t, mask, min_depth, max_depth, crop)
    aligned, _ = align_prediction(pred_t, gt_t, valid, scaling, min_depth, max_depth, clamp_before_scaling)
    out = {}
    for name, region in (("dynamic", valid & dyn), ("static", valid & ~dyn), ("all", valid)):
        rows = per_image_metrics(aligned, gt_t, region)
        summary = mean_metrics(rows)
        summary["images"] = sum(r is not None for r in rows)
        summary["pixels"] = int(region.sum())
        out[name] = summary
    return out

