"""A prediction compared with its ground truth (the demo's clip): error map, metrics, sparsification.

Writes into ``<out>/ground_truth/``: ``depth_gt_color.png`` and ``depth_scaled_color.png`` (the
median-scaled prediction in the same colours),
``error_abs_rel.png`` (``|s Z - Z*| / Z*`` after per-image median scaling ``s``),
``sparsification.png`` (curves of sigma, entropy, the oracle and random) and ``depth_gt.npy``.
"""

from __future__ import annotations

import html
import os
from pathlib import Path

import numpy as np

from .. import viz
from ..utils.atomic import atomic_path
from .depth import save_npy
from .page import Section, table

MIN_DEPTH, MAX_DEPTH = 1e-3, 80.0
_NAMES = {"abs_rel": "abs rel", "rmse": "RMSE [m]", "a1": "outlier rate 1 - delta1"}


def save_sparsification_png(path: str | os.PathLike, curves: dict[str, dict]) -> None:
    """Plot sparsification results (``{"sigma": sparsification(...), "entropy": ...}``) for abs rel, RMSE, a1."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    first = next(iter(curves.values()))
    removed = np.asarray(first["removed"]) * 100
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), dpi=110)
    colors = {"sigma": "tab:red", "entropy": "tab:blue"}
    for ax, metric in zip(axes, ("abs_rel", "rmse", "a1")):
        for name, res in curves.items():
            r = res[metric]
            ax.plot(removed, r["curve"], color=colors.get(name), label=f"{name} (AUSE {r['ause']:.3f})")
        # the oracle depends on the error only, not on the uncertainty: one curve for all
        ax.plot(removed, first[metric]["oracle"], color="k", ls=":", lw=1, label="oracle")
        ax.plot(removed, first[metric]["random"], color="0.5", ls="--", label="random")
        ax.set_title(_NAMES[metric], fontsize=9)
        ax.set_xlabel("most uncertain pixels removed [%]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("sparsification: the metric on the pixels left after removing the most uncertain ones "
                 "(oracle: removing by the true error)", fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, bbox_inches="tight")
    plt.close(fig)


def _finite(d: dict) -> dict:
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in d.items()}


def compare_with_ground_truth(out_dir: str | os.PathLike, result, clip) -> tuple[Section, dict]:
    """Compare one :class:`~deepv2cd.predict.KeyframeResult` with a :class:`~deepv2cd.data.Clip`'s truth.

    Args:
        out_dir: the output folder (``ground_truth/`` is made inside).
        result: the keyframe's prediction (its window must be the clip's frames, keyframe first).
        clip: the clip, with ``depth`` (or ``depth_dense``), ``poses`` and optionally ``dynamic``.

    Returns:
        ``(page section, metrics)``; metrics hold ``protocol``, ``depth`` (``median`` and ``none``
        scaling), ``regions`` (moving / static, when the clip has a mask), ``poses`` and
        ``sparsification`` (AUSE, AURG per uncertainty).
    """
    from ..eval.metrics import align_prediction, depth_metrics, evaluation_mask, region_metrics
    from ..eval.poses import pose_errors
    from ..eval.sparsification import sparsification

    folder = Path(out_dir) / "ground_truth"
    folder.mkdir(parents=True, exist_ok=True)
    gt = (clip.depth_dense if clip.depth_dense is not None else clip.depth).double()[None]
    pred = result.depth.double()[None]
    valid = evaluation_mask(gt, None, MIN_DEPTH, MAX_DEPTH)
    metrics: dict = {"protocol": {"scaling": "median of gt / pred per image (and 'none': metric)",
                                  "min_depth": MIN_DEPTH, "max_depth": MAX_DEPTH, "pixels": int(valid.sum())}}
    med, scale = depth_metrics(pred, gt, scaling="median", min_depth=MIN_DEPTH, max_depth=MAX_DEPTH,
                               return_scales=True)
    metrics["depth"] = {"median": _finite(med), "none": _finite(depth_metrics(pred, gt, scaling="none")),
                        "scale": float(scale[0])}
    aligned, _ = align_prediction(pred, gt, valid, "median", MIN_DEPTH, MAX_DEPTH)

    v = valid[0].numpy()
    gt_np, gt_valid = gt[0].numpy(), gt[0].numpy() > 0
    lo, hi = viz.value_range(gt_np, gt_valid)
    viz.save_colormap_png(folder / "depth_gt_color.png", gt_np, "depth [m]", cmap="magma_r", vmin=lo, vmax=hi,
                          valid=gt_valid, title="ground-truth depth; blank: no ground truth")
    viz.save_colormap_png(folder / "depth_scaled_color.png", aligned[0].numpy(), "depth [m]", cmap="magma_r",
                          vmin=lo, vmax=hi, title=f"predicted depth x {float(scale[0]):.3f} (median scaling), "
                          "colours as the ground truth")
    err = ((aligned - gt).abs() / gt.clamp_min(MIN_DEPTH))[0].numpy()
    viz.save_colormap_png(folder / "error_abs_rel.png", err, "abs rel error |sZ - Z*| / Z*", cmap="inferno",
                          vmin=0.0, vmax=max(float(np.percentile(err[v], 95)) if v.any() else 1.0, 0.05), valid=v,
                          title=f"depth error after median scaling (s = {float(scale[0]):.3f}); blank: no ground truth")
    save_npy(folder / "depth_gt.npy", gt[0])

    rows = [[k, med[k], metrics["depth"]["none"][k]] for k in med]
    parts = [f"<p>Median scaling factor s = {float(scale[0]):.3f} on {int(valid.sum())} pixels with ground truth "
             f"(depth in ({MIN_DEPTH}, {MAX_DEPTH}) m).</p>",
             "<h3>Depth</h3>", table(rows, ["depth metric", "median-scaled", "metric (no scaling)"])]

    if clip.dynamic is not None and bool(clip.dynamic.any()):
        regions = region_metrics(pred, gt, clip.dynamic[None], scaling="median")
        metrics["regions"] = {k: _finite(r) for k, r in regions.items()}
        parts.append("<h3>Moving objects and static scene</h3>")
        parts.append(table([[k, r["abs_rel"], r["a1"], r.get("pixels")] for k, r in regions.items()],
                           ["region (median-scaled)", "abs rel", "a1", "pixels"]))

    errors = pose_errors(result.poses[None].double(), clip.poses[None].double())
    per_frame = [[j + 1, float(errors["rot_deg"][0, j]), float(errors["trans_dir_deg"][0, j]),
                  float(errors["trans_m"][0, j])] for j in range(errors["rot_deg"].shape[1])]
    metrics["poses"] = {"per_frame": [dict(zip(("frame", "rot_deg", "trans_dir_deg", "trans_m"), r))
                                      for r in per_frame], "scale": float(errors["scale"][0])}
    parts.append("<h3>Poses</h3>")
    parts.append(table(per_frame, ["frame", "rotation error [deg]", "translation direction error [deg]",
                                   "translation error [m] (one scale per clip)"]))

    uncertainties = {"sigma": result.sigma, "entropy": result.entropy}
    curves = {name: sparsification(aligned, gt, u.double()[None], mask=valid)
              for name, u in uncertainties.items() if u is not None}
    metrics["sparsification"] = {name: {m: {"ause": c[m]["ause"], "aurg": c[m]["aurg"], "full": c[m]["full"],
                                            "curve": list(map(float, c[m]["curve"]))} for m in _NAMES}
                                 for name, c in curves.items()}
    if curves:
        save_sparsification_png(folder / "sparsification.png", curves)
        parts.append("<h3>Uncertainty</h3>")
        parts.append(table([[f"{name}: {_NAMES[m]}", c[m]["ause"], c[m]["aurg"]] for name, c in curves.items()
                            for m in _NAMES], ["uncertainty: metric", "AUSE (lower is better)",
                                               "AURG (higher is better)"]))
    images = [("ground_truth/depth_gt_color.png", "ground-truth depth"),
              ("ground_truth/depth_scaled_color.png", "prediction, median-scaled"),
              ("ground_truth/error_abs_rel.png", "abs rel error (median-scaled)")]
    if curves:
        images.append(("ground_truth/sparsification.png", "sparsification curves", 1100))
    note = html.escape("SynthDrive renders the clip with exact depth and poses, so every number here is "
                       "against the true scene.")
    return Section("Ground-truth comparison", f"<p class='note'>{note}</p>" + "".join(parts), images), metrics
