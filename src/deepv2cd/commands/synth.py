"""``deepv2cd synth``: write SynthDrive clips to disk in the Virtual KITTI 2 layout."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

NAME = "synth"
HELP = "render SynthDrive clips to disk in the Virtual KITTI 2 layout (plus a simulated lidar)"
DESCRIPTION = """Render SynthDrive clips (procedural dynamic street scenes) and write them as a Virtual KITTI 2
tree: clip i of seed S becomes SceneXX/clone/ with RGB JPEGs, depth PNGs (uint16 cm, 65535 = sky),
instance and class segmentation, intrinsic.txt / extrinsic.txt / bbox.txt / info.txt / colors.txt,
and the simulated 64-beam lidar as KITTI-style PNGs (uint16, metres * 256) in frames/lidar/.
`deepv2cd.data.VKITTI2(DIR)` (or --data vkitti2 --root DIR) reads it back. The folder appears only
when complete."""
EXAMPLE = """examples:
  deepv2cd synth --out synth_vk --clips 8 --size 96x320 --preview
  deepv2cd synth --out synth_vk40 --clips 40 --size 192x1088
  deepv2cd eval --checkpoint CKPT --data vkitti2 --root synth_vk40   # test split: Scene19, Scene39 (5%)"""

PREVIEW_CLIPS = 4


def parse_size(text: str) -> tuple[int, int]:
    """``"HxW"`` -> ``(H, W)``."""
    parts = text.lower().split("x")
    try:
        h, w = (int(p) for p in parts)
    except ValueError:
        raise ValueError(f"--size: expected HEIGHTxWIDTH such as 96x320, got {text!r}") from None
    if h < 8 or w < 8:
        raise ValueError(f"--size: expected at least 8x8 pixels, got {text!r}")
    return h, w


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder (must not exist or be empty, see --overwrite)")
    parser.add_argument("--clips", type=int, required=True, help="number of clips (one sequence each)")
    parser.add_argument("--frames", type=int, default=5, help="frames per clip (default 5)")
    parser.add_argument("--size", default="192x1088", help="image size HEIGHTxWIDTH (default 192x1088)")
    parser.add_argument("--seed", type=int, default=0, help="data-set seed: clip i depends on (seed, i) (default 0)")
    parser.add_argument("--start", type=int, default=0, help="index of the first clip (default 0)")
    parser.add_argument("--stereo", action="store_true", help="also render Camera_1 (0.53 m to the right)")
    parser.add_argument("--preview", action="store_true",
                        help="write preview.png: RGB, dense depth, lidar and moving mask of the first clips")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output folder")


def _label(img: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    im = Image.fromarray(img)
    draw = ImageDraw.Draw(im)
    draw.rectangle([0, 0, 7 * len(text) + 6, 13], fill=(0, 0, 0))
    draw.text((3, 1), text, fill=(255, 255, 255))
    return np.asarray(im)


def contact_sheet(clips) -> np.ndarray:
    """``[H', W', 3]`` uint8: one row per rendered clip: RGB, dense depth, lidar, moving cars."""
    from ..viz import colorize

    rows = []
    for i, r in clips:
        k = r.key
        rgb = r.images[k].astype(np.uint8)
        depth = colorize(r.depth[k], "magma_r", 0.0, 80.0, valid=r.depth[k] > 0)
        lidar = (rgb * 0.3).astype(np.uint8)
        hits = r.lidar[k] > 0
        lidar[hits] = colorize(r.lidar[k], "magma_r", 0.0, 80.0)[hits]
        moving = rgb.copy()
        moving[r.dynamic[k]] = (0.4 * moving[r.dynamic[k]] + 0.6 * np.array([255, 40, 40])).astype(np.uint8)
        moving[r.glass[k]] = (0.5 * moving[r.glass[k]] + 0.5 * np.array([40, 220, 255])).astype(np.uint8)
        tiles = [_label(rgb, f"clip {i} rgb"), _label(depth, "dense depth 0-80 m"),
                 _label(lidar, f"lidar {hits[r.below_horizon[k]].mean():.0%} below horizon"),
                 _label(moving, "moving (red), glass (cyan)")]
        gap = np.full((rgb.shape[0], 4, 3), 255, np.uint8)
        row = np.concatenate([x for t in tiles for x in (t, gap)][:-1], axis=1)
        rows.extend([row, np.full((4, row.shape[1], 3), 255, np.uint8)])
    return np.concatenate(rows[:-1], axis=0)


def run(args) -> int:
    from tqdm import tqdm

    from ..data.synthdrive import SynthDrive
    from ..data.synthdrive.render import render_clip
    from ..data.vkitti2_writer import stereo_poses, write_clip
    from ..utils.atomic import atomic_directory
    from ..viz import save_rgb_png

    size = parse_size(args.size)
    if args.clips < 1:
        raise ValueError(f"--clips: expected at least 1, got {args.clips}")
    if args.frames < 2:
        raise ValueError(f"--frames: expected at least 2, got {args.frames}")
    if args.start < 0 or args.seed < 0:
        raise ValueError("--start and --seed must be non-negative")
    ds = SynthDrive(args.start + args.clips, frames=args.frames, size=size, seed=args.seed)
    last = args.start + args.clips - 1
    width = max(2, len(str(last)))
    out = Path(args.out)
    preview = []
    with atomic_directory(out, overwrite=args.overwrite) as tmp:
        for i in tqdm(range(args.start, last + 1), desc="synth", unit="clip"):
            r = ds.render(i, lidar_frames=tuple(range(args.frames)))
            right = None
            if args.stereo:
                right = render_clip(ds.scene(i), size, np.random.default_rng([args.seed, i, 3]),
                                    lidar_frames=(), poses=stereo_poses(r.poses))
            write_clip(tmp, f"Scene{i:0{width}d}", r, right=right)
            if args.preview and len(preview) < PREVIEW_CLIPS:
                preview.append((i, r))
        if preview:
            save_rgb_png(tmp / "preview.png", contact_sheet(preview))
    print(f"wrote {args.clips} clips ({args.frames} frames, {size[0]}x{size[1]}) to {out}")
    if preview:
        print(f"contact sheet: {out / 'preview.png'}")
    return 0
