"""Poses in dense traffic: the moving part of the real KITTI drive, where most cars move with the camera.

In ``real_kitti_traffic`` the ego car drives at 1-2 m/s towards a bridge (frames 0-50, about
0.2 m a frame at the start, slowing to a stop) among cars and trucks that move at its own speed and
fill half of every frame. To the pixels, a camera standing still explains those vehicles
perfectly; only the road, the bridge and the trees say that it moves. This script measures what
that does to the poses, on the 5-frame clips of keyframes 2-50 (every ``--every``-th), against the
poses of ``deepv2cd lidar-poses`` (``--poses-root``):

- the rotation error and translation direction error of the keyframe-to-neighbour pairs for
  identity poses, the motion network's poses (no five-point poses, no refinement), and
  ``predict``'s as ``deepv2cd eval`` runs it (the five-point poses where the frames, read as large
  as the matching wants, match reliably, else the network's; then the photometric alignment);
- the photometric alignment started from the lidar poses themselves, through the predicted depth
  and through the lidar depth (at 3x the network's size): where it ends shows where the
  photometric cost has its minimum, whatever the start;
- the share of pairs in which zero motion has a lower robust cost than the lidar poses, through the
  lidar depth, for Tukey's biweight (the default) and for the Huber norm.

The depth network of the shipped driving models was fine-tuned on frames 0-54 of this drive (its
lidar depth); the motion networks were not, and the alignment has nothing to fit. So the poses here
are a fair test, the depth is not, and no depth figure is reported.

    python benchmarks/traffic_poses.py --checkpoint weights/deepv2cd-driving \\
        [--checkpoint weights/deepv2d-driving] [--poses-root runs/kitti_poses] [--every 3] [--out PATH]

The lidar poses are written under ``--poses-root`` first when they are not there (about 75 s).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from _compare import ensure_lidar_poses  # beside this script (run as python benchmarks/traffic_poses.py)

ROOT = Path(__file__).resolve().parents[1]
DRIVE = ROOT.parent / "shared" / "data" / "real_kitti_traffic"
SEQUENCE = "2011_09_26/2011_09_26_drive_traffic_sync"
MOVING_KEYFRAMES = range(2, 51)  # the car moves until about frame 52; two neighbours either side


def lidar_depth(native: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """``[H0, W0]`` sparse lidar depth (0: none) -> ``[1, h, w]``: the nearest return in each cell."""
    far = torch.where(native > 0, native, torch.full_like(native, 1e9))
    nearest = -F.adaptive_max_pool2d(-far[None, None], size)[0]
    return torch.where(nearest < 1e8, nearest, torch.zeros_like(nearest))


def pair_errors(poses: torch.Tensor, clip) -> tuple[list, list]:
    from deepv2cd.eval.poses import pose_errors

    e = pose_errors(poses, clip.poses)
    return e["rot_deg"].flatten().tolist(), e["trans_dir_deg"].flatten().tolist()


def match_scale(cfg) -> float:
    """The size ``deepv2cd eval`` reads KITTI frames at for the poses, in times the network's."""
    from deepv2cd.commands.predict import five_point_match_scale

    return max(float(cfg.refinement_scale), five_point_match_scale(cfg))


def evaluate(path: str, dataset, every: int) -> dict:
    from deepv2cd.geometry import PhotometricRefinement, refine_poses_photometric, uncertainty_weights
    from deepv2cd.models import DeepV2cD

    model = DeepV2cD.from_pretrained(path).eval()
    cfg = model.config
    settings = PhotometricRefinement()
    rows: dict[str, tuple[list, list]] = {}

    def add(name, errors):
        rot, tdir = rows.setdefault(name, ([], []))
        rot += errors[0]
        tdir += errors[1]

    still_wins = {"tukey": [], "huber": []}
    for i in range(0, len(dataset), every):
        clip = dataset[i]
        images, K = clip.images[None], clip.intrinsics[None]
        lidar = clip.poses[None].float()
        still = lidar[:, :1].expand_as(lidar).clone()
        identity_rot = pair_errors(still[0], clip)[0]
        add("identity poses", (identity_rot, [float("nan")] * len(identity_rot)))
        pred = model.predict(images, K, refine_poses=False, precision="fp32", pose_source="network")
        add("motion network", pair_errors(pred.poses[0], clip))
        # as deepv2cd eval: five-point poses on the clip's larger frames where reliable, then the alignment
        aligned = model.predict(images, K, precision="fp32", alignment_images=clip.meta["alignment_images"][None])
        add("predict (as deepv2cd eval)", pair_errors(aligned.poses[0], clip))
        # the predicted depth scaled to the lidar's, so that the lidar poses' translations fit it
        native = clip.meta["eval_depth"]
        at_native = F.interpolate(pred.depth[None], size=native.shape, mode="nearest")[0, 0]
        scale = float(native[native > 0].median() / at_native[native > 0].median())
        weights = None if pred.sigma is None else uncertainty_weights(pred.sigma / pred.depth)
        start = refine_poses_photometric(images, pred.depth * scale, lidar, K, settings, weights)[0]
        add("alignment from the lidar poses, predicted depth", pair_errors(start[0], clip))
        # through the lidar depth at 3x the network's size: no depth error left to blame
        size = (3 * cfg.height, 3 * cfg.width)
        big = F.interpolate(clip.images, size=size, mode="bilinear", antialias=True, align_corners=False)[None]
        K3 = K * 3
        Z = lidar_depth(native, size)
        sparse = replace(settings, min_pixels=20, levels=settings.levels + 1)
        out, info = refine_poses_photometric(big, Z, lidar, K3, sparse)
        add("alignment from the lidar poses, lidar depth", pair_errors(out[0], clip))
        for name, norm in (("tukey", sparse), ("huber", replace(sparse, tukey=None))):
            at_lidar = refine_poses_photometric(big, Z, lidar, K3, replace(norm, iterations=1))[1]["cost_before"]
            at_still = refine_poses_photometric(big, Z, still, K3, replace(norm, iterations=1))[1]["cost_before"]
            still_wins[name] += (at_still < at_lidar).flatten().tolist()
    out = {"pairs": len(rows["identity poses"][0]), "rows": {}}
    for name, (rot, tdir) in rows.items():
        out["rows"][name] = {"rot_deg": float(np.mean(rot)), "trans_dir_deg": float(np.nanmean(tdir))
                             if not all(np.isnan(tdir)) else None}
    out["zero_motion_cheaper"] = {name: float(np.mean(v)) for name, v in still_wins.items()}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", action="append", required=True, help="checkpoint path (repeatable)")
    p.add_argument("--poses-root", default=str(ROOT / "runs" / "kitti_poses"))
    p.add_argument("--every", type=int, default=3, help="every k-th keyframe of 2-50 (default 3)")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "traffic_poses.json")
    args = p.parse_args(argv)
    if not DRIVE.is_dir():
        print(f"skipped: the real drive is not at {DRIVE} (see ../shared/data/real_kitti_traffic/README.md)")
        return 0
    if args.every < 1:
        raise SystemExit(f"--every: expected >= 1, got {args.every}")
    from deepv2cd.data.registry import DataRequest, build_dataset
    from deepv2cd.models import DeepV2cD
    from deepv2cd.utils.atomic import atomic_write_text

    results = {"drive": SEQUENCE, "keyframes": [MOVING_KEYFRAMES.start, MOVING_KEYFRAMES.stop - 1],
               "every": args.every, "checkpoints": {}}
    ensure_lidar_poses(DRIVE, args.poses_root)
    split = ROOT / "runs" / "traffic_moving_split.txt"
    split.parent.mkdir(parents=True, exist_ok=True)
    split.write_text("".join(f"{SEQUENCE} {k:010d} l\n" for k in MOVING_KEYFRAMES))
    with torch.inference_mode():
        for path in args.checkpoint:
            cfg = DeepV2cD.from_pretrained(path).config
            data = build_dataset(DataRequest(name="kitti-raw", root=str(DRIVE), split="test", split_file=str(split),
                                             frames=cfg.frames, size=(cfg.height, cfg.width),
                                             options={"poses_root": args.poses_root,
                                                      "alignment_scale": match_scale(cfg)}))
            r = evaluate(path, data, args.every)
            results["checkpoints"][path] = r
            print(f"{path}: {r['pairs']} keyframe-to-neighbour pairs; rotation ° / translation direction °")
            for name, v in r["rows"].items():
                tdir = "-" if v["trans_dir_deg"] is None else f"{v['trans_dir_deg']:.1f}"
                print(f"  {name:50s} {v['rot_deg']:.3f} / {tdir}")
            z = r["zero_motion_cheaper"]
            print(f"  zero motion explains the frames better than the lidar poses (lidar depth): "
                  f"{100 * z['tukey']:.0f} % of pairs (Tukey), {100 * z['huber']:.0f} % (Huber)")
    atomic_write_text(args.out, json.dumps(results, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
