"""The evaluation report: tables in the paper's layout, sparsification plots and sample images.

``write_report(folder, results, samples)`` writes ``report.md`` (images beside it, in
``figures/``) and ``report.html`` (self-contained: the same images embedded as base64 PNG). The
tables follow the paper: Table 1 (abs rel, sq rel, RMSE, RMSE log, delta thresholds), Table 2
(ARE on dynamic, static and all pixels, delta < 1.25), Table 3's "filtered X %" rows (metrics on
the X % most certain pixels), and a plot like the paper's Figure 5 (abs rel against the share of
pixels kept, for the learned sigma, the entropy, a random ranking and the oracle).
"""

from __future__ import annotations

import base64
import html
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..utils.atomic import atomic_path, atomic_write_text
from ..viz import save_colormap_png, save_rgb_png
from .calibration import calibration_table, plot_reliability

DEPTH_COLUMNS = (
    ("abs_rel", "Abs Rel ↓"), ("sq_rel", "Sq Rel ↓"), ("rmse", "RMSE ↓"), ("rmse_log", "RMSE log ↓"),
    ("a1", "δ < 1.25 ↑"), ("a2", "δ < 1.25² ↑"), ("a3", "δ < 1.25³ ↑"),
)
SPARSE_LABELS = {"abs_rel": "abs rel", "rmse": "RMSE [m]", "a1": "outlier rate (1 - δ1)"}


def fmt(value, digits: int = 3) -> str:
    """A table cell: ``digits`` decimals, "-" for a missing value."""
    if value is None:
        return "-"
    if isinstance(value, float) and not np.isfinite(value):
        return "-"
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return str(value)
    return f"{value:.{digits}f}"


def model_label(results: dict) -> str:
    model = results.get("model") or {}
    name = model.get("name", "model")
    ckpt = model.get("checkpoint")
    return f"{name} ({Path(ckpt).name})" if ckpt else name


def depth_table(results: dict) -> tuple[list[str], list[list[str]]]:
    """Table 1 layout with the Table 3 "filtered X %" rows below the full-image row."""
    proto = results.get("protocol", {})
    cfg = (results.get("model") or {}).get("config", {})
    views = proto.get("frames") or cfg.get("frames")
    size = proto.get("size")
    wh = f"{size[1]} × {size[0]}" if size else "-"
    headers = ["Method", "Views", "W × H", *[label for _, label in DEPTH_COLUMNS]]
    name = model_label(results)
    rows = [[name, fmt(views), wh, *[fmt(results["depth"].get(k)) for k, _ in DEPTH_COLUMNS]]]
    by = results.get("filtered_by", "sigma")
    for x, metrics in (results.get("filtered") or {}).items():
        if x == "100":
            continue
        rows.append([f"{name} filtered {x} % ({by})", fmt(views), wh, *[fmt(metrics.get(k)) for k, _ in DEPTH_COLUMNS]])
    constant = results.get("constant_depth") or {}
    if constant:  # one depth for the whole image, scaled as the predictions are
        rows.append(["constant depth (reference)", "-", wh, *[fmt(constant.get(k)) for k, _ in DEPTH_COLUMNS]])
    return headers, rows


def regions_table(results: dict) -> tuple[list[str], list[list[str]]] | None:
    """Table 2 layout: ARE on dynamic / static / all pixels and delta < 1.25 on all."""
    regions = results.get("regions") or {}
    if not regions:
        return None
    headers = ["Method", "ARE Dyn. ↓", "ARE Static ↓", "ARE All ↓", "δ < 1.25 ↑", "dyn. px", "images (dyn.)"]
    dyn, sta, al = regions.get("dynamic", {}), regions.get("static", {}), regions.get("all", {})
    rows = [[model_label(results), fmt(dyn.get("abs_rel")), fmt(sta.get("abs_rel")), fmt(al.get("abs_rel")),
             fmt(al.get("a1")), fmt(dyn.get("pixels")), fmt(dyn.get("images"))]]
    return headers, rows


def sparsification_table(results: dict) -> tuple[list[str], list[list[str]]]:
    """AUSE / AURG per uncertainty and metric (lower AUSE and higher AURG are better)."""
    headers = ["Uncertainty", "AUSE abs rel ↓", "AURG abs rel ↑", "AUSE RMSE ↓", "AURG RMSE ↑",
               "AUSE a1 ↓", "AURG a1 ↑"]
    rows = []
    sparse = results.get("sparsification") or {}
    for name, label in (("sigma", "learned σ"), ("entropy", "entropy"), ("random", "random"), ("oracle", "oracle")):
        block = sparse.get(name)
        if not block:
            continue
        cells = []
        for m in ("abs_rel", "rmse", "a1"):
            cells += [fmt(block[m].get("ause"), 4), fmt(block[m].get("aurg"), 4)]
        rows.append([label, *cells])
    return headers, rows


def poses_table(results: dict) -> tuple[list[str], list[list[str]]] | None:
    poses = results.get("poses") or {}
    if not poses or not poses.get("frames"):
        return None
    headers = ["Method", "rotation [deg] ↓", "translation direction [deg] ↓", "translation [m] (scale-aligned) ↓",
               "frames"]
    rows = [[model_label(results), fmt(poses.get("rot_deg")), fmt(poses.get("trans_dir_deg")),
             fmt(poses.get("trans_m")), fmt(poses.get("frames"))]]
    if poses.get("identity_rot_deg") is not None:
        rows.append(["identity poses", fmt(poses["identity_rot_deg"]), "-", "-", fmt(poses.get("frames"))])
    return headers, rows


def turn_table(results: dict) -> tuple[list[str], list[list[str]]] | None:
    """The pose errors by how far the camera turns from the keyframe (``poses.by_turn``), when the
    data set's frames fall in more than one bin."""
    bins = (results.get("poses") or {}).get("by_turn") or {}
    if len(bins) < 2:
        return None
    headers = ["camera turn [deg]", "frames", "rotation [deg] ↓", "identity poses [deg]",
               "translation direction [deg] ↓"]
    return headers, [[name, fmt(b.get("frames")), fmt(b.get("rot_deg")), fmt(b.get("identity_rot_deg")),
                      fmt(b.get("trans_dir_deg"))] for name, b in bins.items()]


def protocol_lines(results: dict) -> list[str]:
    """``key: value`` lines of every protocol setting."""
    lines = []
    for key, value in (results.get("protocol") or {}).items():
        if value in ("", [], {}, ()):
            continue
        if isinstance(value, (list, tuple)):
            value = ", ".join(str(v) for v in value)
        elif isinstance(value, dict):
            value = "; ".join(f"{k}={v}" for k, v in value.items())
        lines.append(f"{key}: {value}")
    return lines


def protocol_summary(results: dict) -> str:
    """One line: data set, crop, depth range, scaling and clamp order, count."""
    p = results.get("protocol", {})
    crop = p.get("crop") or "none"
    order = "clamp→scale" if p.get("clamp_before_scaling") else "scale→clamp"
    given = f" | poses given: {p['poses_given']}" if p.get("poses_given") else ""
    if p.get("five_point_share") is not None:
        given += f" | five-point poses for {100 * p['five_point_share']:.0f} % of neighbours"
        given += f" ({100 * p['tracked_share']:.0f} % from tracked corners)" if p.get("tracked_share") else ""
    return (f"protocol: {p.get('name')} | crop {crop} | gt in ({p.get('min_depth')}, {p.get('max_depth')}) m | "
            f"scaling {p.get('scaling')} ({order}) | per image, then mean | {results.get('count')} images{given}")


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join(["---"] * len(headers)) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def text_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """Aligned plain-text table for the terminal."""
    widths = [max(len(str(c)) for c in col) for col in zip(headers, *rows)]
    line = lambda cells: "  ".join(str(c).rjust(w) if i else str(c).ljust(w)  # noqa: E731
                                   for i, (c, w) in enumerate(zip(cells, widths)))
    return "\n".join([line(headers), line(["-" * w for w in widths]), *[line(r) for r in rows]])


def html_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def main_table(results: dict) -> str:
    """The terminal summary: the protocol line and the depth table."""
    headers, rows = depth_table(results)
    out = [protocol_summary(results), text_table(headers, rows)]
    regions = regions_table(results)
    if regions:
        out.append(text_table(*regions))
    sp_headers, sp_rows = sparsification_table(results)
    if sp_rows:
        out.append(text_table(sp_headers, sp_rows))
    for table in (calibration_table(results), poses_table(results), turn_table(results)):
        if table:
            out.append(text_table(*table))
    return "\n\n".join(out)


def _kept_percent(results: dict) -> np.ndarray:
    removed = np.asarray(results["sparsification"]["removed"], dtype=np.float64)
    return 100.0 * (1.0 - removed)


def plot_sparsification(path: str | os.PathLike, results: dict) -> None:
    """Figure 5 of the paper: each metric against the share of pixels kept, for sigma, entropy,
    random and the oracle (matplotlib Agg, atomic write)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    sparse = results["sparsification"]
    x = _kept_percent(results)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), dpi=110)
    styles = (("sigma", "learned σ", "tab:red", "-"), ("entropy", "entropy", "tab:blue", "-"),
              ("random", "random", "tab:gray", ":"), ("oracle", "oracle", "black", "--"))
    for ax, m in zip(axes, ("abs_rel", "rmse", "a1")):
        for name, label, color, ls in styles:
            block = sparse.get(name)
            if not block:
                continue
            ax.plot(x, block[m]["curve"], ls, color=color, label=f"{label} (AUSE {fmt(block[m]['ause'], 4)})"
                    if name in ("sigma", "entropy") else label)
        ax.set_xlim(100, 0)
        ax.set_xlabel("pixels kept [%] (most certain first)")
        ax.set_ylabel(SPARSE_LABELS[m])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"Sparsification, {results['protocol'].get('name')} ({results.get('count')} images)", fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    plt.close(fig)


def plot_region_sparsification(path: str | os.PathLike, results: dict) -> bool:
    """Abs rel sparsification on moving objects and on the static scene (paper Fig. 5, KITTI 2015)."""
    regions = results.get("sparsification_regions") or {}
    if not regions:
        return False
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    x = _kept_percent(results)
    fig, ax = plt.subplots(figsize=(6.5, 4), dpi=110)
    colors = {"sigma": "tab:red", "entropy": "tab:blue"}
    for region, ls in (("dynamic", "-"), ("static", "--")):
        oracle_drawn = False
        for name, block in (regions.get(region) or {}).items():
            ax.plot(x, block["abs_rel"]["curve"], ls, color=colors.get(name, "tab:green"),
                    label=f"{name}, {region}")
            if not oracle_drawn:
                ax.plot(x, block["oracle"]["abs_rel"], ls, color="black", alpha=0.6, label=f"oracle, {region}")
                oracle_drawn = True
    ax.set_xlim(100, 0)
    ax.set_xlabel("pixels kept [%] (most certain first)")
    ax.set_ylabel("abs rel")
    ax.set_title("abs rel sparsification: moving objects (solid), static scene (dashed)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    plt.close(fig)
    return True


def write_sample_figures(folder: Path, sample, index: int) -> list[tuple[str, str]]:
    """Colourised image, depth, ground truth, error, sigma, entropy of one sample; ``[(caption, file)]``."""
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    stem = f"sample{index:02d}"

    def add(caption, filename):
        out.append((caption, f"{folder.name}/{filename}"))

    save_rgb_png(folder / f"{stem}_image.png", sample.image)
    add("keyframe", f"{stem}_image.png")
    gt_valid = sample.gt > 0
    hi = float(np.percentile(sample.gt[gt_valid], 95)) if gt_valid.any() else float(np.percentile(sample.depth, 95))
    save_colormap_png(folder / f"{stem}_depth.png", sample.depth, "depth [m] (scale-aligned)", cmap="magma_r",
                      vmin=0.0, vmax=hi, title="predicted depth")
    add("predicted depth", f"{stem}_depth.png")
    save_colormap_png(folder / f"{stem}_gt.png", sample.gt, "ground-truth depth [m]", cmap="magma_r", vmin=0.0,
                      vmax=hi, valid=gt_valid, title="ground truth (white: none)")
    add("ground truth", f"{stem}_gt.png")
    evaluated = np.isfinite(sample.error)
    save_colormap_png(folder / f"{stem}_error.png", np.nan_to_num(sample.error), "abs rel error |d - d*| / d*",
                      cmap="inferno", vmin=0.0, vmax=0.3, valid=evaluated, title="abs rel error (white: not evaluated)")
    add("abs rel error", f"{stem}_error.png")
    if sample.sigma is not None:
        save_colormap_png(folder / f"{stem}_sigma.png", sample.sigma, "σ [m] (learned uncertainty)", cmap="inferno",
                          title="learned uncertainty σ")
        add("learned σ", f"{stem}_sigma.png")
    save_colormap_png(folder / f"{stem}_entropy.png", sample.entropy, "entropy [nats]", cmap="inferno",
                      title="entropy of the depth distribution")
    add("entropy", f"{stem}_entropy.png")
    return out


def _embed(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def write_report(folder: str | os.PathLike, results: dict, samples: Sequence = ()) -> None:
    """Write ``report.md``, ``report.html`` and ``figures/*.png`` into ``folder``."""
    folder = Path(folder)
    figures = folder / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    plot_sparsification(figures / "sparsification.png", results)
    has_regions_plot = plot_region_sparsification(figures / "sparsification_regions.png", results)
    sample_figs = [(s.name, write_sample_figures(figures, s, i)) for i, s in enumerate(samples)]

    sections: list[tuple[str, str, object]] = []  # (title, kind, payload)
    sections.append(("Protocol", "lines", protocol_lines(results)))
    sections.append(("Depth (Table 1 layout; filtered rows as Table 3)", "table", depth_table(results)))
    regions = regions_table(results)
    if regions:
        sections.append(("Dynamic and static scene (Table 2 layout)", "table", regions))
    sections.append(("Uncertainty: sparsification errors", "table", sparsification_table(results)))
    sections.append(("Sparsification curves (Figure 5 layout)", "figure",
                     [("sparsification", "figures/sparsification.png")]
                     + ([("sparsification on moving objects and static scene", "figures/sparsification_regions.png")]
                        if has_regions_plot else [])))
    calibration = calibration_table(results)
    if calibration and plot_reliability(figures / "reliability.png", results):
        sections.append(("Is sigma calibrated? Laplace coverage", "table", calibration))
        sections.append(("Reliability of sigma", "figure", [("reliability", "figures/reliability.png")]))
    poses = poses_table(results)
    if poses:
        sections.append(("Camera poses", "table", poses))
    turns = turn_table(results)
    if turns:
        sections.append(("Camera poses by how far the camera turns from the keyframe", "table", turns))
    for name, figs in sample_figs:
        sections.append((f"Sample: {name}", "figure", figs))

    title = f"Evaluation of {model_label(results)} on {results['protocol'].get('name')}"
    md = [f"# {title}", "", protocol_summary(results), ""]
    body = [f"<h1>{html.escape(title)}</h1>", f"<p><b>{html.escape(protocol_summary(results))}</b></p>"]
    for heading, kind, payload in sections:
        md += [f"## {heading}", ""]
        body.append(f"<h2>{html.escape(heading)}</h2>")
        if kind == "lines":
            md += [f"- {line}" for line in payload] + [""]
            body.append("<ul>" + "".join(f"<li>{html.escape(line)}</li>" for line in payload) + "</ul>")
        elif kind == "table":
            # The protocol goes with every table, so that a copied table keeps its conditions.
            md += [markdown_table(*payload), "", f"*{protocol_summary(results)}*", ""]
            body.append(html_table(*payload))
            body.append(f"<p><i>{html.escape(protocol_summary(results))}</i></p>")
        else:
            for caption, rel in payload:
                md += [f"![{caption}]({rel})", ""]
                body.append(f'<figure><img src="{_embed(folder / rel)}" alt="{html.escape(caption)}">'
                            f"<figcaption>{html.escape(caption)}</figcaption></figure>")
    style = ("body{font-family:sans-serif;max-width:1400px;margin:2em auto;padding:0 1em}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:3px 8px;"
             "text-align:right}td:first-child,th:first-child{text-align:left}img{max-width:100%}"
             "figure{display:inline-block;margin:0.5em;max-width:48%;vertical-align:top}")
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{style}</style></head><body>{''.join(body)}</body></html>\n")
    atomic_write_text(folder / "report.md", "\n".join(md) + "\n")
    atomic_write_text(folder / "report.html", page)
