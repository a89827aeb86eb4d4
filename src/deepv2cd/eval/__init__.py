"""Evaluation with the field's protocols: depth metrics, regions, sparsification, poses, reports.

    >>> import deepv2cd as dv
    >>> dv.eval.depth_metrics(pred, gt, scaling="median", crop="garg")            # doctest: +SKIP
    >>> dv.eval.sparsification(aligned_pred, gt, sigma)["abs_rel"]["ause"]         # doctest: +SKIP
    >>> dv.eval.evaluate(model, dataset, "synthdrive", "eval_out")                 # doctest: +SKIP

See ``docs/evaluation.md`` for every protocol detail.
"""

from .metrics import (
    METRICS,
    align_prediction,
    compute_errors,
    depth_metrics,
    evaluation_mask,
    median,
    region_metrics,
)
from .poses import pose_errors, pose_metrics
from .protocols import CROPS, PROTOCOLS, SCALINGS, Protocol, crop_bounds, crop_mask, protocol_for
from .runner import evaluate, ground_truth, resize_into_box
from .sparsification import KEEP, SPARSIFICATION_METRICS, curve_area, sparsification

__all__ = [
    "CROPS",
    "KEEP",
    "METRICS",
    "PROTOCOLS",
    "SCALINGS",
    "SPARSIFICATION_METRICS",
    "Protocol",
    "align_prediction",
    "compute_errors",
    "crop_bounds",
    "crop_mask",
    "curve_area",
    "depth_metrics",
    "evaluate",
    "evaluation_mask",
    "ground_truth",
    "median",
    "pose_errors",
    "pose_metrics",
    "protocol_for",
    "region_metrics",
    "resize_into_box",
    "sparsification",
]
