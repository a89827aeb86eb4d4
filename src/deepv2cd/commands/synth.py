"""``deepv2cd synth``: write SynthDrive clips in the Virtual KITTI 2 layout, SynthRoom clips in the
TUM RGB-D layout."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

NAME = "synth"
HELP = "render SynthDrive (Virtual KITTI 2 layout, plus a lidar) or SynthRoom (TUM RGB-D layout) clips to disk"
DESCRIPTION = """Render procedural clips and write them in the layout of a real data set.

--dataset synthdrive (dynamic street scenes): a Virtual KITTI 2 tree. Clip i of seed S becomes
SceneXX/clone/ with RGB JPEGs, depth PNGs (uint16 cm, 65535 = sky), instance and class segmentation,
intrinsic.txt / extrinsic.txt / bbox.txt / info.txt / colors.txt, and the simulated 64-beam lidar as
KITTI-style PNGs (uint16, metres * 256) in frames/lidar/. `deepv2cd.data.VKITTI2(DIR)` (or --data
vkitti2 --root DIR) reads it back.

--dataset synthroom (hand-held indoor scenes): one TUM RGB-D sequence per clip, room_XXX/ with
rgb/ and depth/ PNGs (16 bits, 5000 per metre), rgb.txt, depth.txt, groundtruth.txt (timestamp tx ty
tz qx qy qz qw) and intrinsics.txt. --depth sensor writes what a Kinect-like sensor returns (holes,
noise growing with depth) instead of the true depth. `deepv2cd.data.TUMRGBD(DIR)` (or --data
tum-rgbd --root DIR) reads it back.

The folder appears only when complete."""
EXAMPLE = """examples:
  deepv2cd synth --out synth_vk --clips 8 --size 96x320 --preview
  deepv2cd synth --out synth_vk40 --clips 40 --size 192x1088
  deepv2cd eval --checkpoint CKPT --data vkitti2 --root synth_vk40   # test split: Scene19, Scene39 (5%)
  deepv2cd synth --dataset synthroom --out rooms --clips 20 --size 480x640 --depth sensor --preview
  deepv2cd eval --checkpoint weights/deepv2cd-indoor --data tum-rgbd --root rooms"""

PREVIEW_CLIPS = 4
DATASETS = ("synthdrive", "synthroom")
DEFAULT_SIZES = {"synthdrive": "192x1088", "synthroom": "480x640"}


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
    parser.add_argument("--dataset", choices=DATASETS, default="synthdrive",
                        help="synthdrive (Virtual KITTI 2 layout) or synthroom (TUM RGB-D layout); default synthdrive")
    parser.add_argument("--out", required=True, help="output folder (must not exist or be empty, see --overwrite)")
    parser.add_argument("--clips", type=int, required=True, help="number of clips (one sequence each)")
    parser.add_argument("--frames", type=int, default=5, help="frames per clip (default 5)")
    parser.add_argument("--size", default=None,
                        help="image size HEIGHTxWIDTH (default 192x1088 for synthdrive, 480x640 for synthroom)")
    parser.add_argument("--seed", type=int, default=0, help="data-set seed: clip i depends on (seed, i) (default 0)")
    parser.add_argument("--start", type=int, default=0, help="index of the first clip (default 0)")
    parser.add_argument("--stereo", action="store_true", help="synthdrive: also render Camera_1 (0.53 m to the right)")
    parser.add_argument("--depth", choices=("dense", "sensor"), default="dense",
                        help="synthroom: write the true depth (dense, default) or a simulated RGB-D sensor's (sensor)")
    parser.add_argument("--fps", type=float, default=30.0, help="synthroom: frame rate of the time stamps (default 30)")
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


def _tile_grid(rows: list[list[np.ndarray]]) -> np.ndarray:
    """Rows of equal-sized tiles as one image, 4 white pixels between tiles and rows."""
    lines = []
    for tiles in rows:
        gap = np.full((tiles[0].shape[0], 4, 3), 255, np.uint8)
        line = np.concatenate([x for t in tiles for x in (t, gap)][:-1], axis=1)
        lines.extend([line, np.full((4, line.shape[1], 3), 255, np.uint8)])
    return np.concatenate(lines[:-1], axis=0)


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
        rows.append(tiles)
    return _tile_grid(rows)


def room_contact_sheet(clips) -> np.ndarray:
    """``[H', W', 3]`` uint8: one row per rendered room clip: RGB, depth, sensor depth, what moves."""
    from ..data.synthroom import MAX_DEPTH
    from ..viz import colorize

    rows = []
    for i, r in clips:
        k = r.key
        rgb = r.images[k].astype(np.uint8)
        depth = colorize(r.depth[k], "magma_r", 0.0, MAX_DEPTH, valid=r.depth[k] > 0)
        sensor = r.sensor[k]
        holes = sensor <= 0
        sensed = colorize(sensor, "magma_r", 0.0, MAX_DEPTH, valid=~holes)
        moving = rgb.copy()
        moving[r.dynamic[k]] = (0.4 * moving[r.dynamic[k]] + 0.6 * np.array([255, 40, 40])).astype(np.uint8)
        moving[r.shiny[k]] = (0.5 * moving[r.shiny[k]] + 0.5 * np.array([40, 220, 255])).astype(np.uint8)
        tiles = [_label(rgb, f"clip {i} {r.motion}"), _label(depth, "depth 0-10 m"),
                 _label(sensed, f"RGB-D sensor, {holes.mean():.0%} holes"),
                 _label(moving, "moving (red), shiny (cyan)")]
        rows.append(tiles)
    return _tile_grid(rows)


def _write_rooms(args, size, out: Path) -> list:
    from tqdm import tqdm

    from ..data.synthroom import SynthRoom
    from ..data.tum_writer import write_tum_sequence
    from ..utils.atomic import atomic_directory

    ds = SynthRoom(args.start + args.clips, frames=args.frames, size=size, seed=args.seed)
    last = args.start + args.clips - 1
    width = max(3, len(str(last)))
    preview = []
    with atomic_directory(out, overwrite=args.overwrite) as tmp:
        for i in tqdm(range(args.start, last + 1), desc="synth", unit="clip"):
            r = ds.render(i, sensor_frames=tuple(range(args.frames)))
            depth = np.stack([r.sensor[t] for t in range(args.frames)]) if args.depth == "sensor" else r.depth
            # each sequence gets its own time base, as separate recordings do
            write_tum_sequence(tmp / f"room_{i:0{width}d}", r.images, depth, r.poses, r.intrinsics, fps=args.fps,
                               start_time=1000.0 * (i + 1))
            if args.preview and len(preview) < PREVIEW_CLIPS:
                preview.append((i, r))
        if preview:
            from ..viz import save_rgb_png

            save_rgb_png(tmp / "preview.png", room_contact_sheet(preview))
    return preview


def run(args) -> int:
    from tqdm import tqdm

    from ..data.synthdrive import SynthDrive
    from ..data.synthdrive.render import render_clip
    from ..data.vkitti2_writer import stereo_poses, write_clip
    from ..utils.atomic import atomic_directory
    from ..viz import save_rgb_png

    size = parse_size(args.size or DEFAULT_SIZES[args.dataset])
    if args.clips < 1:
        raise ValueError(f"--clips: expected at least 1, got {args.clips}")
    if args.frames < 2:
        raise ValueError(f"--frames: expected at least 2, got {args.frames}")
    if args.start < 0 or args.seed < 0:
        raise ValueError("--start and --seed must be non-negative")
    if args.fps <= 0:
        raise ValueError(f"--fps: expected a positive frame rate, got {args.fps}")
    if args.dataset == "synthroom":
        if args.stereo:
            raise ValueError("--stereo: only --dataset synthdrive renders a stereo partner")
        out = Path(args.out)
        preview = _write_rooms(args, size, out)
        print(f"wrote {args.clips} TUM RGB-D sequences ({args.frames} frames, {size[0]}x{size[1]}, "
              f"{args.depth} depth) to {out}")
        if preview:
            print(f"contact sheet: {out / 'preview.png'}")
        return 0
    if args.depth != "dense":
        raise ValueError("--depth sensor: only --dataset synthroom simulates an RGB-D sensor")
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
