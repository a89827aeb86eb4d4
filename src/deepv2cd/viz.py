"""Colourised images of depth, uncertainty and error maps, with colour bars.

All functions take numpy arrays or tensors ``[H, W]`` and return or write 8-bit RGB.
"""

from __future__ import annotations

import os

import numpy as np

from .utils.atomic import atomic_path


def _to_numpy(values) -> np.ndarray:
    if hasattr(values, "detach"):
        values = values.detach().cpu().numpy()
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 2:
        raise ValueError(f"values: expected a 2D map [H, W], got shape {list(arr.shape)}")
    return arr


def value_range(values, valid=None, percentile: float = 95.0) -> tuple[float, float]:
    """A robust display range: ``(min, given percentile)`` of the finite (and valid) values."""
    arr = _to_numpy(values)
    mask = np.isfinite(arr) if valid is None else np.isfinite(arr) & np.asarray(valid, dtype=bool)
    if not mask.any():
        return 0.0, 1.0
    lo, hi = float(arr[mask].min()), float(np.percentile(arr[mask], percentile))
    return (lo, hi) if hi > lo else (lo, lo + 1.0)


def colorize(values, cmap: str = "magma", vmin: float | None = None, vmax: float | None = None,
             valid=None, invalid_color=(0, 0, 0)) -> np.ndarray:
    """Map a 2D array to ``[H, W, 3]`` uint8 RGB through a matplotlib colour map.

    Args:
        values: ``[H, W]``.
        cmap: matplotlib colour-map name (``magma_r`` for depth: near is bright).
        vmin, vmax: display range (default: :func:`value_range`).
        valid: optional ``[H, W]`` bool; invalid pixels get ``invalid_color``.

    Example:
        >>> colorize(np.array([[0.0, 1.0]]), "gray", 0, 1)[0, 1].tolist()
        [255, 255, 255]
    """
    import matplotlib

    arr = _to_numpy(values)
    lo, hi = value_range(arr, valid)
    lo = lo if vmin is None else vmin
    hi = hi if vmax is None else vmax
    norm = np.clip((arr - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
    rgb = (matplotlib.colormaps[cmap](np.nan_to_num(norm))[..., :3] * 255 + 0.5).astype(np.uint8)
    bad = ~np.isfinite(arr)
    if valid is not None:
        bad |= ~np.asarray(valid, dtype=bool)
    rgb[bad] = invalid_color
    return rgb


# colour-map figures: 8 inches at 120 dpi (960 px), shown at about 520 px in index.html; labels at
# these sizes stay about 10 px high in the thumbnails (the test checks the arithmetic)
FIGURE_WIDTH_IN = 8.0
FIGURE_DPI = 120
BAR_LABEL_PT = 12
BAR_TICK_PT = 11


def displayed_text_px(points: float, shown_width_px: float) -> float:
    """Height in screen pixels of ``points``-sized text of a colour-map figure shown ``shown_width_px`` wide."""
    return points * FIGURE_DPI / 72.0 * shown_width_px / (FIGURE_WIDTH_IN * FIGURE_DPI)


def colour_bar_label(label: str, values, valid=None, vmax: float | None = None, percentile: float = 95.0) -> str:
    """The colour bar's label, saying where the display range clips the values.

    With no ``vmax`` the bar ends at the ``percentile`` of the values; when values lie above it the
    label says so and gives the true maximum, e.g. ``"depth [m] (clipped at p95 = 50; max 80)"``.

    Example:
        >>> colour_bar_label("depth [m]", np.array([[1.0, 2.0, 3.0, 100.0]]), percentile=50)
        'depth [m] (clipped at p50 = 2.5; max 100)'
        >>> colour_bar_label("depth [m]", np.array([[1.0, 2.0]]), vmax=5.0)
        'depth [m]'
    """
    arr = _to_numpy(values)
    mask = np.isfinite(arr) if valid is None else np.isfinite(arr) & np.asarray(valid, dtype=bool)
    if not mask.any():
        return label
    top = float(arr[mask].max())
    hi = value_range(arr, valid, percentile)[1] if vmax is None else float(vmax)
    if top <= hi * (1 + 1e-6):
        return label
    where = f"p{percentile:g} = {hi:.3g}" if vmax is None else f"{hi:.3g}"
    return f"{label} (clipped at {where}; max {top:.3g})"


def save_colormap_png(path: str | os.PathLike, values, label: str, cmap: str = "magma",
                      vmin: float | None = None, vmax: float | None = None, valid=None,
                      title: str | None = None) -> None:
    """Write a figure of the colourised map with a labelled colour bar (atomic write).

    Args:
        path: ``.png`` file.
        values: ``[H, W]``.
        label: colour-bar label with the unit, e.g. ``"depth [m]"``.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    arr = _to_numpy(values)
    lo, hi = value_range(arr, valid)
    lo = lo if vmin is None else vmin
    hi = hi if vmax is None else vmax
    shown = np.ma.masked_where(~np.isfinite(arr) if valid is None else ~np.asarray(valid, bool), arr)
    h, w = arr.shape
    fig_w = FIGURE_WIDTH_IN
    fig_h = max(1.6, fig_w * h / w + 0.9)
    fig, ax = plt.subplots(figsize=(fig_w, fig_h), dpi=FIGURE_DPI)
    im = ax.imshow(shown, cmap=cmap, vmin=lo, vmax=hi, interpolation="nearest")
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=12)
    text = colour_bar_label(label, arr, valid, vmax)
    bar = fig.colorbar(im, ax=ax, orientation="horizontal", fraction=0.08, pad=0.04,
                       extend="max" if text != label else "neither")
    # large enough to stay legible in the page's thumbnails (the figure is shown at about 40 %)
    bar.set_label(text, fontsize=BAR_LABEL_PT)
    bar.ax.tick_params(labelsize=BAR_TICK_PT)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, bbox_inches="tight")
    plt.close(fig)


def save_rgb_png(path: str | os.PathLike, rgb) -> None:
    """Write an ``[H, W, 3]`` uint8 (or float 0-255) image as PNG (atomic write)."""
    from PIL import Image

    arr = rgb.detach().cpu().numpy() if hasattr(rgb, "detach") else np.asarray(rgb)
    if arr.ndim != 3 or arr.shape[-1] != 3:
        raise ValueError(f"rgb: expected [H, W, 3], got shape {list(arr.shape)}")
    arr = np.clip(arr, 0, 255).astype(np.uint8)
    with atomic_path(path) as tmp:
        Image.fromarray(arr).save(tmp, format="PNG")
