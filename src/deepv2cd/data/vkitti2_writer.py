"""Write rendered SynthDrive clips in the Virtual KITTI 2 layout (plus KITTI-style lidar PNGs).

One clip becomes one sequence ``<root>/SceneXX/<variation>/`` with its frames in time order
(frame ids ``0 .. N-1``), so :class:`~deepv2cd.data.VKITTI2` reads it back as one window centred on
the clip's keyframe, in the same frame order as :class:`~deepv2cd.data.SynthDrive` gives it.

Files per sequence, as in the published data set (``textgt``, ``rgb``, ``depth``,
``instanceSegmentation``, ``classSegmentation`` archives):
``intrinsic.txt`` and ``extrinsic.txt`` (one row per frame and camera 0 and 1, world-to-camera),
``bbox.txt``, ``info.txt``, ``colors.txt``, ``frames/rgb/Camera_0/rgb_%05d.jpg``,
``frames/depth/Camera_0/depth_%05d.png`` (uint16 cm, 65535 = sky),
``frames/instanceSegmentation/Camera_0/instancegt_%05d.png`` (palette PNG, trackID + 1),
``frames/classSegmentation/Camera_0/classgt_%05d.png`` (RGB, colors.txt), and the simulated scan
``frames/lidar/Camera_0/lidar_%05d.png`` (uint16, metres * 256, 0 = no return).

Write into a staging folder (:func:`deepv2cd.utils.atomic.atomic_directory`) so that a reader never
sees half a tree.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .synthdrive.render import RenderedClip
from .synthdrive.textures import CLASSES
from .vkitti2_files import (
    BBOX_HEADER,
    COLORS_HEADER,
    EXTRINSIC_HEADER,
    INFO_HEADER,
    INTRINSIC_HEADER,
    LIDAR_SCALE,
    SKY_CM,
    STEREO_BASELINE,
)


def _num(v: float) -> str:
    """Shortest text that reads back as the same float32 (intrinsics) or to 1e-9 (poses)."""
    return format(float(v), ".9g")


def stereo_poses(poses: np.ndarray) -> np.ndarray:
    """World-to-camera poses of Camera_1, ``STEREO_BASELINE`` to the right of Camera_0."""
    shift = np.eye(4)
    shift[0, 3] = -STEREO_BASELINE
    return shift[None] @ poses


def _palette() -> list[int]:
    rng = np.random.default_rng(7)
    colours = rng.integers(40, 256, (256, 3))
    colours[0] = 0
    return [int(v) for v in colours.reshape(-1)]


def _bbox_rows(r: RenderedClip, camera: int) -> list[str]:
    rows = []
    h, w = r.depth.shape[1:]
    for f in range(r.num_frames):
        inst = r.instance[f]
        for track in r.tracks:
            mask = inst == track.track_id + 1
            count = int(mask.sum())
            if count == 0:
                continue
            vs, us = np.nonzero(mask)
            left, right, top, bottom = int(us.min()), int(us.max()), int(vs.min()), int(vs.max())
            occupancy = count / ((right - left + 1) * (bottom - top + 1))
            box = r.boxes2d[f, track.track_id]
            if np.all(np.isfinite(box)) and box[1] > box[0] and box[3] > box[2]:
                area = (box[1] - box[0]) * (box[3] - box[2])
                inside = max(0.0, min(box[1], w - 0.5) - max(box[0], -0.5)) * max(
                    0.0, min(box[3], h - 0.5) - max(box[2], -0.5))
                truncation = float(np.clip(1.0 - inside / area, 0.0, 1.0))
            else:
                truncation = 1.0  # partly behind the camera
            rows.append(f"{f} {camera} {track.track_id} {left} {right} {top} {bottom} {count} "
                        f"{truncation:.7g} {occupancy:.7g} {track.moving}")
    return rows


def _write_frames(r: RenderedClip, seq: Path, camera: int) -> None:
    from PIL import Image

    cam = f"Camera_{camera}"
    dirs = {k: seq / "frames" / k / cam for k in ("rgb", "depth", "instanceSegmentation", "classSegmentation")}
    if r.lidar:
        dirs["lidar"] = seq / "frames" / "lidar" / cam
    for d in dirs.values():
        d.mkdir(parents=True, exist_ok=True)
    palette = _palette()
    class_rgb = np.array([c for _, c in CLASSES], np.uint8)
    for f in range(r.num_frames):
        Image.fromarray(r.images[f].astype(np.uint8)).save(dirs["rgb"] / f"rgb_{f:05d}.jpg", quality=95)
        depth = r.depth[f]
        cm = np.where(depth > 0, np.clip(np.rint(depth * 100.0), 1, SKY_CM - 1), SKY_CM).astype(np.uint16)
        Image.fromarray(cm).save(dirs["depth"] / f"depth_{f:05d}.png")
        inst = Image.fromarray(np.clip(r.instance[f], 0, 255).astype(np.uint8), mode="P")
        inst.putpalette(palette)
        inst.save(dirs["instanceSegmentation"] / f"instancegt_{f:05d}.png")
        Image.fromarray(class_rgb[r.semantic[f]]).save(dirs["classSegmentation"] / f"classgt_{f:05d}.png")
        if f in r.lidar:
            lid = np.clip(np.rint(r.lidar[f] * LIDAR_SCALE), 0, 65535).astype(np.uint16)
            Image.fromarray(lid).save(dirs["lidar"] / f"lidar_{f:05d}.png")


def write_clip(root, scene: str, rendered: RenderedClip, variation: str = "clone",
               right: RenderedClip | None = None) -> Path:
    """Write one rendered clip as the sequence ``root/scene/variation``.

    Args:
        root: output folder (a staging folder, see the module docstring).
        scene: ``"SceneXX"``.
        rendered: the clip (Camera_0).
        variation: Virtual KITTI 2 variation name.
        right: the same clip rendered from Camera_1 (``stereo_poses``); its text rows are written
            in any case, its images only when given.

    Returns:
        The sequence folder.
    """
    seq = Path(root) / scene / variation
    seq.mkdir(parents=True, exist_ok=True)
    r = rendered
    fx, fy, cx, cy = (np.float32(v) for v in r.intrinsics)
    poses = {0: r.poses, 1: stereo_poses(r.poses) if right is None else right.poses}
    intr, extr = [INTRINSIC_HEADER], [EXTRINSIC_HEADER]
    for f in range(r.num_frames):
        for cam in (0, 1):
            intr.append(f"{f} {cam} {_num(fx)} {_num(fy)} {_num(cx)} {_num(cy)}")
            extr.append(f"{f} {cam} " + " ".join(_num(v) for v in poses[cam][f].reshape(-1)))
    (seq / "intrinsic.txt").write_text("\n".join(intr) + "\n")
    (seq / "extrinsic.txt").write_text("\n".join(extr) + "\n")
    bbox = [BBOX_HEADER] + _bbox_rows(r, 0) + ([] if right is None else _bbox_rows(right, 1))
    (seq / "bbox.txt").write_text("\n".join(bbox) + "\n")
    info = [INFO_HEADER] + [f"{t.track_id} {t.label} {t.model} {t.colour}" for t in r.tracks]
    (seq / "info.txt").write_text("\n".join(info) + "\n")
    colors = [COLORS_HEADER] + [f"{name} {c[0]} {c[1]} {c[2]}" for name, c in CLASSES]
    (seq / "colors.txt").write_text("\n".join(colors) + "\n")
    _write_frames(r, seq, 0)
    if right is not None:
        _write_frames(right, seq, 1)
    return seq
