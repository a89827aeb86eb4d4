"""``index.html``: one self-contained page showing every output of a prediction, per keyframe.

The page has no external resources (no scripts, fonts or style sheets from the web): the style is
inline and the PNGs are embedded as data URIs, so the file can be opened or mailed on its own.
When the images of a long video would make the page heavier than ``embed_limit`` bytes, they are
linked by relative path instead (the page then works inside its output folder).
"""

from __future__ import annotations

import base64
import html
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..utils.atomic import atomic_write_text

EMBED_LIMIT = 24 * 2**20

_STYLE = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:24px;color:#222;max-width:1500px}
h1{font-size:1.5em;margin-bottom:4px} h2{font-size:1.2em;margin-top:28px;border-bottom:1px solid #ddd}
h3{font-size:1.05em;margin:18px 0 6px} .note{color:#555;font-size:.9em}
.warn{background:#fff3cd;border:1px solid #e0c36a;padding:8px 12px;margin:8px 0;border-radius:4px}
.grid{display:flex;flex-wrap:wrap;gap:12px;align-items:flex-start}
figure{margin:0;max-width:100%} figure img{width:100%;border:1px solid #ccc}
figcaption{font-size:.8em;color:#555;text-align:center}
table{border-collapse:collapse;font-size:.85em;margin:6px 0}
td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}
th{background:#f3f3f3} td:first-child,th:first-child{text-align:left} table.kv td{text-align:left}
.files a{margin-right:10px;font-size:.85em} code{background:#f4f4f4;padding:1px 3px}
"""


@dataclass
class Section:
    """An extra block of the page (the demo's ground-truth comparison, for instance).

    Attributes:
        title: heading.
        html: trusted HTML shown under the heading (build it with :func:`table` and :func:`html.escape`).
        images: ``(path relative to the output folder, caption)`` or ``(path, caption, width)``
            shown after ``html``.
        width: display width of the images in pixels (unless an image gives its own).
    """

    title: str
    html: str = ""
    images: list[tuple] = field(default_factory=list)
    width: int = 520


def table(rows: Sequence[Sequence[object]], header: Sequence[str], cls: str | None = None) -> str:
    """An HTML table (cells escaped; floats with 4 significant digits).

    Example:
        >>> table([["abs_rel", 0.123456]], ["metric", "value"])
        '<table><tr><th>metric</th><th>value</th></tr><tr><td>abs_rel</td><td>0.1235</td></tr></table>'
    """
    def cell(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        return "" if v is None else str(v)

    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(cell(v))}</td>" for v in r) + "</tr>" for r in rows)
    attr = f' class="{html.escape(cls)}"' if cls else ""
    return f"<table{attr}><tr>{head}</tr>{body}</table>"


class _Images:
    def __init__(self, root: Path, embed: bool) -> None:
        self.root, self.embed = root, embed

    def tag(self, rel: str, caption: str, width: int) -> str:
        path = self.root / rel
        if not path.is_file():
            return ""
        if self.embed:
            src = "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")
        else:
            src = html.escape(rel)
        return (f'<figure style="width:{width}px"><a href="{html.escape(rel)}"><img src="{src}" '
                f'alt="{html.escape(caption)}"></a><figcaption>{html.escape(caption)}</figcaption></figure>')


def _link(rel: str, text: str) -> str:
    return f'<a href="{html.escape(rel)}">{html.escape(text)}</a>'


_FILE_LABELS = [
    ("depth_png", "depth.png (16-bit, mm)"), ("depth_npy", "depth.npy (m)"), ("sigma_npy", "sigma.npy (m)"),
    ("entropy_npy", "entropy.npy"), ("confidence_npy", "confidence.npy"), ("ply", "points.ply"),
    ("poses_kitti", "poses (KITTI)"), ("poses_tum", "poses (TUM)"),
]


def _keyframe_block(kf: dict, images: _Images) -> str:
    files = kf["files"]
    figs = [("image", "keyframe"), ("depth_color", "depth"), ("sigma_color", "learned uncertainty sigma"),
            ("entropy_color", "entropy (baseline uncertainty)")]
    grid = "".join(images.tag(files[k], cap, 360) for k, cap in figs if k in files)
    links = " ".join(_link(files[k], label) for k, label in _FILE_LABELS if k in files)
    s = kf["stats"]
    stats = (f"depth {s['depth_min']:.2f} / {s['depth_median']:.2f} / {s['depth_max']:.2f} m (min / median / max)"
             + (f", mean sigma {s['sigma_mean']:.3f} m" if s.get("sigma_mean") is not None else ", no sigma head")
             + f", mean entropy {s['entropy_mean']:.3f}, point cloud: {s['points']} points"
             + (f" (the {s['keep_percent']:g}% most certain by {s['points_kept_by']})"
                if s.get("keep_percent", 100) < 100 else "")
             + (f", translation parallax {s['parallax_px']:.2f} px" if s.get("parallax_px") is not None else ""))
    motion = table([[m["frame"], m["distance"], m["axial"], m["rotation_deg"]] for m in kf.get("motion", [])],
                   ["neighbour frame", "distance to keyframe [m]", "|z| / distance", "rotation [deg]"])
    window = ", ".join(html.escape(str(n)) for n in kf["window_names"])
    return (f'<h3 id="{html.escape(kf["dir"])}">keyframe {kf["frame"]}: {html.escape(str(kf["name"]))}</h3>'
            f'<div class="note">window: {window}</div><div class="grid">{grid}</div>'
            f'<div class="note">{html.escape(stats)}</div><div class="files">{links}</div>{motion}')


def write_index(out_dir: str | os.PathLike, summary: dict, sections: Sequence[Section] = (),
                embed_limit: int = EMBED_LIMIT) -> Path:
    """Write ``index.html`` into ``out_dir`` from a prediction summary (see ``summary.json``).

    Args:
        out_dir: the output folder; image paths in ``summary`` and ``sections`` are relative to it.
        summary: ``title``, ``warnings``, ``input``, ``model``, ``options``, ``keyframes``, ``trajectory``.
        sections: extra blocks placed before the keyframes.
        embed_limit: embed the PNGs when their total size is below this many bytes.

    Returns:
        The page's path.
    """
    root = Path(out_dir)
    pngs = [kf["files"][k] for kf in summary.get("keyframes", []) for k in kf["files"]
            if k.endswith(("color", "image"))]
    pngs += [img[0] for s in sections for img in s.images]
    if summary.get("trajectory"):
        pngs.append(summary["trajectory"]["plot"])
    total = sum((root / p).stat().st_size for p in pngs if (root / p).is_file())
    images = _Images(root, embed=total <= embed_limit)

    title = html.escape(summary.get("title", "deepv2cd prediction"))
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{title}</title>"
             f"<style>{_STYLE}</style></head><body><h1>{title}</h1>"]
    for w in summary.get("warnings", []):
        parts.append(f'<div class="warn">{html.escape(w)}</div>')
    inp, model, opts = summary.get("input", {}), summary.get("model", {}), summary.get("options", {})
    rows = [
        ["input", inp.get("source")], ["frames", inp.get("frames")], ["size (H x W)", inp.get("size")],
        ["intrinsics fx, fy, cx, cy", inp.get("intrinsics")], ["intrinsics from", inp.get("intrinsics_source")],
        ["lens distortion undone (k1 k2 p1 p2 k3)", inp.get("distortion") or "none (a pinhole camera)"],
        ["checkpoint", model.get("checkpoint")], ["window frames", opts.get("frames")],
        ["stride", opts.get("stride")], ["iterations", opts.get("iterations")], ["pose mode", opts.get("mode")],
        ["keyframes", len(summary.get("keyframes", []))],
    ]
    parts.append(table([[k, "" if v is None else str(v)] for k, v in rows], ["setting", "value"], cls="kv"))
    if not images.embed:
        parts.append('<p class="note">Images are linked, not embedded (too many for one page): keep this file '
                     'in its folder.</p>')
    for s in sections:
        parts.append(f"<h2>{html.escape(s.title)}</h2>{s.html}<div class='grid'>"
                     + "".join(images.tag(img[0], img[1], img[2] if len(img) > 2 else s.width)
                               for img in s.images) + "</div>")
    traj = summary.get("trajectory")
    if traj:
        parts.append("<h2>Trajectory</h2><div class='grid'>" + images.tag(traj["plot"], "camera path", 420)
                     + "</div><div class='files'>" + " ".join(_link(traj[k], f) for k, f in
                     [("kitti", "KITTI odometry"), ("tum", "TUM"), ("frames", "frame of each line")] if k in traj)
                     + "</div><p class='note'>Both files hold camera-to-world poses, the first frame at the "
                     "origin. KITTI: 12 numbers a line, the 3x4 matrix row-major. TUM: timestamp tx ty tz qx qy "
                     "qz qw.</p>")
    kfs = summary.get("keyframes", [])
    parts.append(f"<h2>Keyframes ({len(kfs)})</h2>")
    if len(kfs) > 1:
        parts.append("<p class='note'>" + " ".join(_link("#" + k["dir"], str(k["frame"])) for k in kfs) + "</p>")
    parts.extend(_keyframe_block(kf, images) for kf in kfs)
    parts.append("<p class='note'>Depth PNGs are 16-bit millimetres (0 = no depth). Point clouds are in each "
                 "keyframe's camera coordinates (x right, y down, z forward, metres).</p></body></html>")
    path = root / "index.html"
    atomic_write_text(path, "\n".join(parts))
    return path
