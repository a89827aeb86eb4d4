"""The shipped models' poses on real clips without ground truth, against a classical reference.

For each real demo clip in ``../shared/data/real/`` (KITTI with the driving model, NYU and ScanNet
with the indoor model) it runs ``predict`` as the command does (frames read at up to
``refinement_scale`` times the network's size) and compares, per keyframe-to-neighbour pair, the
rotation and translation direction of

- ``predict``'s poses (the motion network's, then the photometric alignment),
- the motion network's alone (``refine_poses=False``),
- identity poses (rotation only: their error is the reference's own rotation),

with SIFT + five-point RANSAC on the frames at their full size (:mod:`deepv2cd.eval.classical`).
Only pairs the reference supports well (``reliable``: >= 100 inliers, >= 50 % of the matches)
count in the means; the rest are listed. Two checks of the reference itself come first, where
truth exists: SynthDrive's test clips at 3x the driving model's size (true poses) and the moving
part of ``real_kitti_traffic`` (lidar poses, ``--poses-root``), where traffic that moves with
the camera defeats it.

    python benchmarks/classical_reference.py [--driving weights/deepv2cd-driving]
        [--indoor weights/deepv2cd-indoor] [--refinement-scale 2] [--out PATH]

Needs OpenCV (``pip install opencv-python-headless``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
CLIPS = ROOT.parent / "shared" / "data" / "real"
DRIVE = ROOT.parent / "shared" / "data" / "real_kitti_traffic"
SEQUENCE = "2011_09_26/2011_09_26_drive_traffic_sync"
MODEL_FOR = {"kitti": "driving", "nyu": "indoor", "scannet": "indoor"}


def mean(rows: list[dict], key: str, reliable_only: bool = True) -> float | None:
    v = [r[key] for r in rows if (r["reliable"] or not reliable_only) and not math.isnan(r[key])]
    return float(np.mean(v)) if v else None


def reference_on_synthdrive(clips: int = 16) -> dict:
    from deepv2cd.data.registry import DataRequest, build_dataset
    from deepv2cd.eval.classical import reference_agreement

    ds = build_dataset(DataRequest(name="synthdrive", split="test", frames=5, size=(192, 576), limit=clips))
    rows = []
    for i in range(len(ds)):
        c = ds[i]
        rows += with_truth_rotation(reference_agreement(c.images, c.intrinsics, {"truth": c.poses}), c.poses, 0)
    return summarise(rows, ("truth",), identity_key="truth_rotation_deg")


def reference_on_traffic(poses_root: str) -> dict | None:
    from deepv2cd.data.kitti_calib import load_kitti_calibration
    from deepv2cd.data.raster import read_rgb
    from deepv2cd.eval.classical import reference_agreement
    from deepv2cd.io.poses import read_poses_kitti

    poses_file = Path(poses_root) / SEQUENCE / "poses_lidar_image_02.txt"
    if not DRIVE.is_dir() or not poses_file.is_file():
        return None
    K = load_kitti_calibration(DRIVE / "2011_09_26", 2, imu=False).intrinsics.tolist()
    w2c = read_poses_kitti(poses_file)
    frames = DRIVE / SEQUENCE / "image_02" / "data"
    rows = []
    for k in range(2, 51, 3):  # the moving keyframes, as benchmarks/traffic_poses.py
        ids = [k - 2, k - 1, k, k + 1, k + 2]
        images = torch.stack([read_rgb(frames / f"{i:010d}.png") for i in ids])
        rows += with_truth_rotation(reference_agreement(images, K, {"lidar": w2c[ids]}, keyframe=2), w2c[ids], 2)
    return summarise(rows, ("lidar",), identity_key="truth_rotation_deg")


def with_truth_rotation(rows: list[dict], truth: torch.Tensor, keyframe: int) -> list[dict]:
    """Adds each pair's true rotation angle (identity poses' error against the truth)."""
    from deepv2cd.eval.classical import rotation_deg

    g = truth.double().numpy()
    for r in rows:
        r["truth_rotation_deg"] = rotation_deg(g[keyframe], g[r["frame"]])
    return rows


def summarise(rows: list[dict], names: tuple[str, ...], identity_key: str = "reference_rotation_deg") -> dict:
    """Means over the reliable pairs (and, under ``all_pairs``, over all); ``identity_rot_deg``: the
    rotation angle of the pose that identity poses are scored against."""
    out = {"pairs": len(rows), "reliable_pairs": sum(r["reliable"] for r in rows),
           "identity_rot_deg": mean(rows, identity_key)}
    for n in names:
        out[f"{n}_rot_deg"], out[f"{n}_dir_deg"] = mean(rows, f"{n}_rot_deg"), mean(rows, f"{n}_dir_deg")
    out["all_pairs"] = {k: mean(rows, k, reliable_only=False) for k in
                        (identity_key, *(f"{n}_{e}_deg" for n in names for e in ("rot", "dir")))}
    return out


def on_clip(model, folder_path: Path, refinement_scale: float) -> dict:
    from deepv2cd.data import ImageFolder
    from deepv2cd.eval.classical import reference_agreement
    from deepv2cd.models.refinement import refinement_size

    cfg = model.config
    full = ImageFolder(folder_path)
    size = refinement_size(full.original_size, (cfg.height, cfg.width), refinement_scale)
    folder = ImageFolder(folder_path, size=size)
    images = folder.images()
    with torch.inference_mode():
        predicted = model.predict(images, folder.intrinsics, keyframe=0, pose_source="network").poses[0]
        network = model.predict(images, folder.intrinsics, keyframe=0, refine_poses=False,
                                    pose_source="network").poses[0]
    rows = reference_agreement(full.images(), full.intrinsics, {"predict": predicted, "network": network})
    return {"read_at": list(size), **summarise(rows, ("predict", "network")), "per_pair": rows}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--driving", default=str(ROOT / "weights" / "deepv2cd-driving"))
    p.add_argument("--indoor", default=str(ROOT / "weights" / "deepv2cd-indoor"))
    p.add_argument("--refinement-scale", type=float, default=None,
                   help="override the checkpoints' refinement_scale (the alignment's size over the network's)")
    p.add_argument("--poses-root", default=str(ROOT / "runs" / "kitti_poses"))
    p.add_argument("--skip-checks", action="store_true", help="skip the two checks of the reference itself")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "classical_reference.json")
    args = p.parse_args(argv)
    try:
        import cv2  # noqa: F401
    except ImportError:
        print("skipped: needs OpenCV (pip install opencv-python-headless)")
        return 0
    if not CLIPS.is_dir():
        print(f"skipped: the real clips are not at {CLIPS}")
        return 0
    from _compare import ensure_lidar_poses  # beside this script

    from deepv2cd.models import DeepV2cD
    from deepv2cd.utils.atomic import atomic_write_text

    results: dict = {"reference": "SIFT (4000) + ratio 0.8 + five-point RANSAC (1 px), full-size frames",
                     "reliable": ">= 100 inliers and >= 50 % of the matches", "checks": {}, "clips": {}}
    if not args.skip_checks:
        results["checks"]["synthdrive_test_192x576"] = sd = reference_on_synthdrive()
        print(f"reference vs SynthDrive's true poses (16 test clips at 192x576): rotation {sd['truth_rot_deg']:.3f}° "
              f"(identity {sd['identity_rot_deg']:.3f}°), direction {sd['truth_dir_deg']:.2f}°, "
              f"{sd['reliable_pairs']}/{sd['pairs']} pairs reliable")
        if DRIVE.is_dir():
            ensure_lidar_poses(DRIVE, args.poses_root)
            tr = reference_on_traffic(args.poses_root)
            results["checks"]["real_kitti_traffic_moving"] = tr
            a = tr["all_pairs"]
            print(f"reference vs lidar poses (real_kitti_traffic, moving keyframes 2-50), all pairs: rotation "
                  f"{a['lidar_rot_deg']:.3f}° (identity {a['truth_rotation_deg']:.3f}°), direction "
                  f"{a['lidar_dir_deg']:.2f}°; {tr['reliable_pairs']}/{tr['pairs']} pairs reliable")
    models = {}
    for kind, path in (("driving", args.driving), ("indoor", args.indoor)):
        m = DeepV2cD.from_pretrained(path).eval()
        if args.refinement_scale is not None:
            m.config = replace(m.config, refinement_scale=args.refinement_scale)
        models[kind] = (m, path)
    results["models"] = {k: v[1] for k, v in models.items()}
    print("clip        pairs  reliable  rotation ° predict / network / identity   direction ° predict / network")
    f = lambda v, d: "-" if v is None else f"{v:.{d}f}"  # noqa: E731
    for folder in sorted(d for d in CLIPS.iterdir() if d.is_dir()):
        kind = MODEL_FOR.get(folder.name.split("_")[0])
        if kind is None:
            continue
        model, _ = models[kind]
        r = on_clip(model, folder, model.config.refinement_scale)
        results["clips"][folder.name] = {"model": kind, **r}
        print(f"{folder.name:<11} {r['pairs']:>5} {r['reliable_pairs']:>9}  {f(r['predict_rot_deg'], 3):>8} / "
              f"{f(r['network_rot_deg'], 3)} / {f(r['identity_rot_deg'], 3)}   {f(r['predict_dir_deg'], 2):>10} / "
              f"{f(r['network_dir_deg'], 2)}")
    atomic_write_text(args.out, json.dumps(results, indent=1, default=float) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
