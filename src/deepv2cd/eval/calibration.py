"""Is the learned sigma calibrated? Coverage of Laplace intervals, a reliability curve, one error number.

The paper's sigma is the scale ``b`` of the Laplace target distribution of the focal loss
(``P*(z) ~ exp(-|z - Z*| / sigma)``). If the depth error followed that distribution,
``P(|e| <= k sigma) = 1 - exp(-k)``: 39 % of pixels within 0.5 sigma, 63 % within 1 sigma, 86 %
within 2 and 95 % within 3. Here ``e = aligned depth - ground truth`` and sigma is multiplied by
the same per-image scale as the depth (median scaling scales both).

Reported (pooled over every evaluated pixel of every image):

- ``coverage``: observed vs Laplace fraction for k = 0.5, 1, 2, 3;
- ``reliability``: for probability levels p = 0.05, 0.10, ..., 0.95 the observed fraction within
  the Laplace interval of mass p (``|e| <= -ln(1 - p) sigma``); a calibrated sigma lies on the
  diagonal, an over-confident one below it;
- ``calibration_error``: the mean ``|observed - p|`` over those levels (0 = calibrated; the
  regression calibration error of Kuleshov et al., 2018, for a Laplace predictive distribution);
- ``sigma_scale``: the factor sigma would need for its median to be right (``median(|e| / sigma)
  / ln 2``; > 1: over-confident).

Example:
    >>> acc = CalibrationAccumulator()
    >>> gen = torch.Generator().manual_seed(0)
    >>> e = torch.distributions.Laplace(0.0, 2.0).sample((200000,))
    >>> acc.add(10.0 + e, torch.full_like(e, 10.0), torch.full_like(e, 2.0))
    >>> round(acc.results()["calibration_error"], 2)
    0.0
"""

from __future__ import annotations

import math

import numpy as np
import torch

COVERAGE_K = (0.5, 1.0, 2.0, 3.0)
LEVELS = tuple(round(0.05 * i, 2) for i in range(1, 20))


def laplace_coverage(k: float) -> float:
    """``P(|e| <= k b)`` for a Laplace distribution of scale ``b``: ``1 - exp(-k)``."""
    return 1.0 - math.exp(-k)


def laplace_radius(p: float) -> float:
    """The k of the central Laplace interval of mass ``p``: ``-ln(1 - p)``."""
    return -math.log(1.0 - p)


class CalibrationAccumulator:
    """Pools ``|e| / sigma`` over images; :meth:`results` gives coverage, reliability and the error."""

    def __init__(self) -> None:
        self.within_k = np.zeros(len(COVERAGE_K))
        self.within_level = np.zeros(len(LEVELS))
        self.pixels = 0
        self._ratios: list[np.ndarray] = []  # a sample per image, for the median

    def add(self, aligned: torch.Tensor, gt: torch.Tensor, sigma: torch.Tensor, mask: torch.Tensor | None = None,
            keep: int = 20000) -> None:
        """Add one image: ``aligned`` depth, ``gt`` and the equally scaled ``sigma`` (any matching shapes)."""
        if mask is None:
            mask = torch.ones_like(gt, dtype=torch.bool)
        ratio = ((aligned - gt).abs()[mask] / sigma[mask].clamp_min(1e-9)).double().cpu().numpy()
        if ratio.size == 0:
            return
        self.pixels += ratio.size
        self.within_k += np.array([(ratio <= k).sum() for k in COVERAGE_K])
        self.within_level += np.array([(ratio <= laplace_radius(p)).sum() for p in LEVELS])
        step = max(1, ratio.size // keep)
        self._ratios.append(ratio[::step])

    def results(self) -> dict:
        if not self.pixels:
            return {}
        observed = self.within_level / self.pixels
        ratios = np.concatenate(self._ratios)
        return {
            "pixels": int(self.pixels),
            "coverage": {f"{k:g}": {"observed": float(c / self.pixels), "laplace": laplace_coverage(k)}
                         for k, c in zip(COVERAGE_K, self.within_k)},
            "reliability": {"levels": list(LEVELS), "observed": [float(v) for v in observed]},
            "calibration_error": float(np.mean(np.abs(observed - np.array(LEVELS)))),
            "sigma_scale": float(np.median(ratios) / math.log(2.0)),
        }


def calibration_table(results: dict) -> tuple[list[str], list[list[str]]] | None:
    """Rows of the report's calibration table (None when the model has no sigma)."""
    cal = results.get("calibration") or {}
    if not cal:
        return None
    headers = ["", *[f"|e| <= {k} sigma" for k in cal["coverage"]], "calibration error", "sigma x needed"]
    observed = [f"{100 * v['observed']:.1f} %" for v in cal["coverage"].values()]
    laplace = [f"{100 * v['laplace']:.1f} %" for v in cal["coverage"].values()]
    return headers, [["observed", *observed, f"{cal['calibration_error']:.3f}", f"{cal['sigma_scale']:.2f}"],
                     ["Laplace", *laplace, "0", "1"]]


def plot_reliability(path, results: dict) -> bool:
    """Write the reliability plot (observed vs nominal coverage of the Laplace intervals); False without sigma."""
    cal = results.get("calibration") or {}
    if not cal:
        return False
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from ..utils.atomic import atomic_path

    levels = cal["reliability"]["levels"]
    fig, ax = plt.subplots(figsize=(4.2, 4.0), dpi=120)
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="calibrated")
    ax.plot(levels, cal["reliability"]["observed"], "o-", color="C0", ms=3,
            label=f"learned sigma (error {cal['calibration_error']:.3f})")
    ax.set_xlabel("Laplace interval mass p  (|e| <= -ln(1-p) sigma)")
    ax.set_ylabel("observed fraction of pixels")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("Reliability of sigma", fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    plt.close(fig)
    return True
