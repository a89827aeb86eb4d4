"""Geometric consistency of a checkpoint on the real demo clips (KITTI, NYU, ScanNet; no ground truth).

For every clip in ``../shared/data/real/`` (keyframe = first file), read as ``deepv2cd predict``
reads it (with the pose refinement on, at up to ``refinement_scale`` times the network's size, where
the poses are aligned and the warp is measured; the five-point poses match the frames read again
as large as ``predict`` reads them for it, up to 1280 pixels wide), it prints and writes to JSON:

- the photometric error (mean |I_key - I_j warped|, grey levels 0-255, over the pixels valid under
  the predicted warp, averaged over neighbours) with the predicted depth and poses, with identity
  poses, and with the predicted poses but a constant depth;
- per neighbour: |c_z| / |c| for its camera centre c in the keyframe's coordinates (1 = straight
  along the optical axis, expected on KITTI, where the car drives along the road), the distance
  and the rotation angle;
- the time of one prediction.

    python benchmarks/real_clips.py [--checkpoint weights/deepv2cd-driving] [--out real_clips.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "real"


def read_as_predict(model, folder_path: Path):
    """The clip's ``ImageFolder`` read as ``deepv2cd predict`` reads it: at up to ``refinement_scale``
    times the network's size with the pose refinement on (the poses are aligned there), else at the
    network's; and the same frames read for the five-point matching (None where that is the same size)."""
    from types import SimpleNamespace

    from deepv2cd.commands.predict import read_size
    from deepv2cd.data import ImageFolder
    from deepv2cd.predict import pose_refinement_used

    args = SimpleNamespace(input=str(folder_path), crop=False)
    size = read_size(args, model.config, pose_refinement_used(model, None))
    match = read_size(args, model.config, pose_refinement_used(model, None), five_point=True)
    return ImageFolder(folder_path, size=size), None if match == size else ImageFolder(folder_path, size=match)


def evaluate_clip(model, folder_path: Path, iterations: int | None) -> dict:
    """The clip read as ``deepv2cd predict`` reads it (:func:`read_as_predict`), predicted and measured."""
    from deepv2cd.predict import camera_motion, photometric_error

    folder, match = read_as_predict(model, folder_path)
    images = folder.images()
    start = time.perf_counter()
    pred = model.predict(images, folder.intrinsics, iterations=iterations, keyframe=0,
                         alignment_images=None if match is None else match.images())
    seconds = time.perf_counter() - start
    photo = photometric_error(images, pred.depth[0], pred.poses[0], folder.intrinsics, keyframe=0)
    motion = camera_motion(pred.poses[0], keyframe=0)
    return {
        "frames": len(folder), "size": list(folder.size), "seconds": seconds, "photometric": photo,
        "consistent": photo["predicted"] < photo["identity"],
        "axial_min": min(m["axial"] for m in motion), "axial_mean": sum(m["axial"] for m in motion) / len(motion),
        "rotation_max_deg": max(m["rotation_deg"] for m in motion), "motion": motion,
        "depth_median": float(pred.depth[0].median()),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", default=str(ROOT / "weights" / "deepv2cd-driving"))
    p.add_argument("--data", default=str(DEFAULT_DATA), help="folder of the real clips")
    p.add_argument("--iterations", type=int, default=None)
    p.add_argument("--untrained", action="store_true", help="use a random cpu-preset model (a smoke test)")
    p.add_argument("--out", default=str(ROOT / "benchmarks" / "real_clips.json"))
    args = p.parse_args(argv)

    from deepv2cd.models import DeepV2cD, ModelConfig

    data = Path(args.data)
    if not data.is_dir():
        print(f"real clips not found at {data}", file=sys.stderr)
        return 2
    if args.untrained:
        torch.manual_seed(0)
        model, weights = DeepV2cD(ModelConfig.preset("cpu")).eval(), "untrained cpu preset"
    else:
        from deepv2cd.commands.predict import resolve_checkpoint

        try:
            path = resolve_checkpoint(args.checkpoint)
        except FileNotFoundError as exc:
            print(f"{exc} (or pass --untrained for a smoke test)", file=sys.stderr)
            return 2
        model = DeepV2cD.from_pretrained(path)
        resolved = Path(path).resolve()  # recorded relative to the repository where it lies inside
        weights = str(resolved.relative_to(ROOT)) if resolved.is_relative_to(ROOT) else str(path)

    results = {}
    print(f"weights: {weights}; model input {model.config.height} x {model.config.width}")
    print(f"{'clip':<10} {'frames':>6} {'photo pred':>10} {'identity':>9} {'const Z':>8} {'pred<id':>7} "
          f"{'axial min':>9} {'axial mean':>10} {'rot max':>8} {'time s':>7}")
    for clip in sorted(p for p in data.iterdir() if p.is_dir()):
        r = evaluate_clip(model, clip, args.iterations)
        results[clip.name] = r
        ph = r["photometric"]
        print(f"{clip.name:<10} {r['frames']:>6} {ph['predicted']:>10.2f} {ph['identity']:>9.2f} "
              f"{ph['constant_depth']:>8.2f} {str(r['consistent']):>7} {r['axial_min']:>9.3f} "
              f"{r['axial_mean']:>10.3f} {r['rotation_max_deg']:>8.2f} {r['seconds']:>7.2f}")
    report = {"weights": weights, "size": [model.config.height, model.config.width],
              "iterations": args.iterations or model.config.iterations, "clips": results}
    from deepv2cd.utils.atomic import atomic_write_text

    out = Path(args.out)
    atomic_write_text(out, json.dumps(report, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
