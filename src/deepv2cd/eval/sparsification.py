"""Sparsification curves: how well an uncertainty ranks a prediction's errors.

The procedure is mono-uncertainty's ``compute_aucs`` (Poggi et al., CVPR 2020), per image:

1. Rank the evaluated pixels by uncertainty (higher = less certain). At step ``t = 0 .. steps-1``
   remove the ``100 t / steps`` % most uncertain pixels (numpy percentile of the negated
   uncertainty, pixels ``>=`` it are kept, so ties stay together) and compute the metric on the
   rest: the **curve** (``steps`` values, fractions removed ``0, 1/steps, .., 1 - 1/steps``).
2. The **oracle** ranks the pixels by their true error for that metric instead (abs rel by
   ``|gt - pred| / gt``, RMSE by ``(gt - pred)^2``, the outlier rate by ``max(gt/pred, pred/gt)``).
3. The **random** curve is what a random ranking gives in expectation: the full-image metric at
   every step.
4. Areas are trapezoids over the fraction removed in ``[0, 1]``, with the value 0 appended at 1
   (all pixels removed), as in mono-uncertainty. ``AUSE = area(curve) - area(oracle)``,
   ``AURG = full-image metric - area(curve)``.

The metrics are abs rel, RMSE and the outlier rate ``a1 = 1 - delta1`` (share of pixels with
``max(gt/pred, pred/gt) >= 1.25``). Every quantity is computed per image, then averaged over
images. The prediction is used as given: align its scale (and clamp it) first, e.g. with
:func:`~.metrics.align_prediction`.

Besides the curves, ``"keep"`` holds the seven depth metrics (:mod:`.metrics`, where ``a1`` is the
delta < 1.25 accuracy) after keeping only the X % most certain pixels of each image.
"""

from __future__ import annotations

import numpy as np
import torch

from .metrics import METRICS, as_maps

SPARSIFICATION_METRICS = ("abs_rel", "rmse", "a1")
KEEP = (100, 95, 90, 80, 70, 50)


def curve_area(curve, steps: int | None = None) -> float:
    """Trapezoid area of a sparsification curve over the fraction removed, with 0 appended at 1.

    Example:
        >>> curve_area([1.0, 1.0])     # points at 0 and 0.5, then 0 at 1: 0.5 + 0.25
        0.75
    """
    y = np.append(np.asarray(curve, dtype=np.float64), 0.0)
    steps = len(y) - 1 if steps is None else steps
    dx = 1.0 / steps
    return float(np.sum((y[1:] + y[:-1]) * 0.5 * dx))


def _seven_metrics(gt: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    thresh = np.maximum(gt / pred, pred / gt)
    diff = gt - pred
    return {
        "abs_rel": float(np.mean(np.abs(diff) / gt)),
        "sq_rel": float(np.mean(diff**2 / gt)),
        "rmse": float(np.sqrt(np.mean(diff**2))),
        "rmse_log": float(np.sqrt(np.mean((np.log(gt) - np.log(pred)) ** 2))),
        "a1": float(np.mean(thresh < 1.25)),
        "a2": float(np.mean(thresh < 1.25**2)),
        "a3": float(np.mean(thresh < 1.25**3)),
    }


def _kept_counts(score: np.ndarray, removed_percent: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Order of the pixels from most to least certain, and how many are kept at each removal level.

    ``score`` is the certainty (the negated uncertainty). As in mono-uncertainty, the pixels kept
    after removing q % are those with ``score >= percentile(score, q)``.
    """
    order = np.argsort(-score, kind="stable")  # most certain first
    thresholds = np.percentile(score, removed_percent)
    ascending = np.sort(score)
    kept = score.size - np.searchsorted(ascending, thresholds, side="left")
    return order, np.maximum(kept, 1)


def _curve_values(err: dict[str, np.ndarray], order: np.ndarray, kept: np.ndarray, metric: str) -> np.ndarray:
    """The metric on the ``kept[i]`` first pixels of ``order``, for every i (prefix sums, one sort)."""
    if metric == "abs_rel":
        c = np.cumsum(err["abs_rel"][order])
        return c[kept - 1] / kept
    if metric == "rmse":
        c = np.cumsum(err["sq"][order])
        return np.sqrt(c[kept - 1] / kept)
    c = np.cumsum(err["outlier"][order])
    return c[kept - 1] / kept


def _image_sparsification(gt: np.ndarray, pred: np.ndarray, unc: np.ndarray, steps: int,
                          keep: tuple[int, ...]) -> dict:
    ratio = np.maximum(gt / pred, pred / gt)
    err = {
        "abs_rel": np.abs(gt - pred) / gt,
        "sq": (gt - pred) ** 2,
        "outlier": (ratio >= 1.25).astype(np.float64),
    }
    # The oracle's ranking for each metric: its per-pixel error.
    oracle_rank = {"abs_rel": err["abs_rel"], "rmse": err["sq"], "a1": ratio}
    removed = np.array([100.0 / steps * t for t in range(steps)])

    order, kept = _kept_counts(-unc, removed)
    out = {}
    for m in SPARSIFICATION_METRICS:
        curve = _curve_values(err, order, kept, m)
        o_order, o_kept = _kept_counts(-oracle_rank[m], removed)
        oracle = _curve_values(err, o_order, o_kept, m)
        full = float(_curve_values(err, order, np.array([gt.size]), m)[0])
        area = curve_area(curve, steps)
        out[m] = {
            "curve": curve,
            "oracle": oracle,
            "random": np.full(steps, full),
            "ause": area - curve_area(oracle, steps),
            "aurg": full - area,
            "full": full,
        }
    kept_metrics = {}
    score = -unc
    for x in keep:
        sub = score >= np.percentile(score, 100.0 - x)
        kept_metrics[str(x)] = _seven_metrics(gt[sub], pred[sub])
    out["keep"] = kept_metrics
    return out


def sparsification(pred, gt, uncertainty, mask=None, steps: int = 50, keep: tuple[int, ...] = KEEP) -> dict:
    """Sparsification curves, AUSE and AURG of ``uncertainty`` for abs rel, RMSE and the outlier rate.

    Args:
        pred: ``[B, H, W]`` or ``[H, W]`` depth, already scale-aligned and clamped (metres).
        gt: same shape, ground truth (metres), 0 = none.
        uncertainty: same shape, higher = less certain (e.g. sigma, or the entropy).
        mask: optional same-shape bool; only ``mask & (gt > 0)`` is evaluated.
        steps: number of removal steps, each removing ``1 / steps`` of the pixels (50: 2 %).
        keep: percentages X for the metrics after keeping the X % most certain pixels.

    Returns:
        A dict, every value the mean over images with an evaluated pixel:

        - ``"abs_rel"``, ``"rmse"``, ``"a1"`` (outlier rate): ``{"curve", "oracle", "random"}``
          (lists of ``steps`` values at fractions removed ``"removed"``), ``"ause"``, ``"aurg"``,
          ``"full"`` (the metric on all pixels);
        - ``"removed"``: the fractions removed, ``[0, 1/steps, ..]``;
        - ``"keep"``: ``{"100": {seven metrics}, "95": ..}`` on the X % most certain pixels;
        - ``"images"``: the number of images evaluated.

    Example:
        >>> gt = torch.rand(1, 8, 8) * 10 + 1
        >>> pred = gt * (1 + 0.3 * torch.rand(1, 8, 8))
        >>> s = sparsification(pred, gt, (pred - gt).abs() / gt)    # a perfect uncertainty
        >>> abs(s["abs_rel"]["ause"]) < 1e-12
        True
    """
    if steps < 1:
        raise ValueError(f"steps: expected a positive number, got {steps}")
    if any(not 0 < x <= 100 for x in keep):
        raise ValueError(f"keep: expected percentages in (0, 100], got {list(keep)}")
    gt_t = as_maps("gt", gt)
    pred_t = as_maps("pred", pred)
    unc_t = as_maps("uncertainty", uncertainty)
    if pred_t.shape != gt_t.shape or unc_t.shape != gt_t.shape:
        raise ValueError(f"pred, uncertainty: expected the shape of gt {list(gt_t.shape)}, got "
                         f"{list(pred_t.shape)}, {list(unc_t.shape)}")
    valid = gt_t > 0
    if mask is not None:
        m = as_maps("mask", mask, dtype=torch.bool)
        if m.shape != gt_t.shape:
            raise ValueError(f"mask: expected shape {list(gt_t.shape)}, got {list(m.shape)}")
        valid &= m
    if (valid & ~(torch.isfinite(pred_t) & (pred_t > 0))).any():
        raise ValueError("pred: evaluated pixels must be finite and positive (align and clamp the prediction first)")
    if (valid & ~torch.isfinite(unc_t)).any():
        raise ValueError("uncertainty: evaluated pixels must be finite")

    per_image = []
    for b in range(gt_t.shape[0]):
        v = valid[b]
        if v.any():
            per_image.append(_image_sparsification(
                gt_t[b][v].cpu().numpy(), pred_t[b][v].cpu().numpy(), unc_t[b][v].cpu().numpy(), steps, keep))
    return mean_sparsification(per_image, steps, keep)


def mean_sparsification(per_image: list[dict], steps: int = 50, keep: tuple[int, ...] = KEEP) -> dict:
    """Average per-image sparsification results (as :func:`sparsification` returns for one image each)."""
    # Results already averaged over several images carry their count; empty ones carry 0 and drop out.
    per_image = [r for r in per_image if r.get("images", 1) > 0]
    out: dict = {"removed": [t / steps for t in range(steps)], "images": 0}
    n = sum(r.get("images", 1) for r in per_image)
    out["images"] = n

    def wmean(values, weights):
        return np.average(np.asarray(values, dtype=np.float64), axis=0, weights=weights)

    weights = [r.get("images", 1) for r in per_image]
    for m in SPARSIFICATION_METRICS:
        if not per_image:
            nan = [float("nan")] * steps
            out[m] = {"curve": nan, "oracle": nan, "random": nan, "ause": float("nan"), "aurg": float("nan"),
                      "full": float("nan")}
            continue
        out[m] = {
            k: wmean([r[m][k] for r in per_image], weights).tolist() for k in ("curve", "oracle", "random")
        }
        for k in ("ause", "aurg", "full"):
            out[m][k] = float(wmean([r[m][k] for r in per_image], weights))
    out["keep"] = {
        str(x): {k: (float(wmean([r["keep"][str(x)][k] for r in per_image], weights)) if per_image else float("nan"))
                 for k in METRICS}
        for x in keep
    }
    return out
