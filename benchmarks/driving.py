"""The driving models side by side: SynthDrive test, the real KITTI drive's validation frames, the demo clips.

For each checkpoint (DeepV2cD and the DeepV2D baseline, before and after each real stage):

- SynthDrive's fixed test split (dense ground truth, per-image median scaling, cap 80 m): the
  seven depth metrics, AUSE of sigma and of the entropy, sigma's calibration;
- the real drive's validation frames (``configs/splits/kitti_traffic_val.txt``: KITTI raw layout,
  raw velodyne ground truth, Garg crop, median scaling, cap 80 m, the protocol of the Eigen split):
  depth metrics, sparsification (sigma vs entropy vs random vs oracle), calibration, and pose errors
  against the lidar poses with the identity poses' rotation error beside them;
- the KITTI demo clips of ``../shared/data/real``: the warp error with the predicted depth and
  poses over the one with identity poses, and how much the translations lie along the optical axis.

    python benchmarks/driving.py --checkpoint NAME=PATH [--checkpoint NAME=PATH ...] \\
        [--poses-root runs/kitti_poses (written there when missing)] [--out benchmarks/results/driving] \\
        [--refine-poses | --no-refine-poses]

Writes ``OUT.json`` (every number) and ``OUT.md`` (the tables).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from _compare import add_refine_option, compare, depth_block, ensure_lidar_poses, load_model  # beside this script
from _compare import f as _f

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
REAL_DRIVE = SHARED / "real_kitti_traffic"
VAL_SPLIT = ROOT / "configs" / "splits" / "kitti_traffic_val.txt"


def _depth_block(results: dict) -> dict:
    out = depth_block(results, ("sigma", "entropy", "random", "oracle"))
    cal = results.get("calibration") or {}
    if cal:
        out["coverage"] = {k: v["observed"] for k, v in cal["coverage"].items()}
    poses = results.get("poses") or {}
    for k in ("rot_deg", "identity_rot_deg", "trans_dir_deg", "trans_m"):
        if k in poses:
            out[f"pose_{k}"] = poses[k]
    return out


def evaluate_checkpoint(path: str, poses_root: str, out_dir: Path | None, refine_poses: bool | None = None) -> dict:
    from deepv2cd.data.registry import DataRequest, build_dataset
    from deepv2cd.eval import evaluate
    model = load_model(path, refine_poses)
    cfg = model.config
    size = (cfg.height, cfg.width)
    row: dict = {"checkpoint": path, "size": list(size), "pose_refinement": cfg.photometric_refinement}
    synth = build_dataset(DataRequest(name="synthdrive", split="test", frames=cfg.frames, size=size))
    row["synthdrive_test"] = _depth_block(evaluate(model, synth, "synthdrive", None, progress=False, report=False))
    if REAL_DRIVE.is_dir():
        # as deepv2cd eval does: the poses aligned on the frames at up to refinement_scale x the size
        alignment = {"alignment_scale": cfg.refinement_scale} if cfg.photometric_refinement else {}
        real = build_dataset(DataRequest(name="kitti-raw", root=str(REAL_DRIVE), split="test",
                                         split_file=str(VAL_SPLIT), frames=cfg.frames, size=size,
                                         options={"poses_root": poses_root, **alignment}))
        folder = None if out_dir is None else out_dir / f"real_{Path(path).name}"
        row["real_val"] = _depth_block(evaluate(model, real, "kitti-raw", folder, progress=False, overwrite=True))
    demos = sorted(p for p in (SHARED / "real").glob("kitti_*") if p.is_dir())
    row["demo_clips"] = {}
    for clip in demos:
        row["demo_clips"][clip.name] = demo_clip(model, clip)
    return row


def demo_clip(model, folder_path: Path) -> dict:
    """Warp error ratio (predicted / identity poses) and the neighbours' axial share on a real clip."""
    from real_clips import evaluate_clip  # beside this script (run as python benchmarks/driving.py)

    r = evaluate_clip(model, folder_path, None)
    return {"warp_vs_identity": r["photometric"]["predicted"] / r["photometric"]["identity"],
            "axial_mean": r["axial_mean"], "axial_min": r["axial_min"], "rotation_max_deg": r["rotation_max_deg"],
            "read_at": r["size"]}


def markdown(rows: dict) -> str:
    lines = ["# Driving models", "",
             "SynthDrive test: 64 clips, dense ground truth, per-image median scaling, (0.001, 80) m. "
             "Real: the KITTI raw drive `real_kitti_traffic`, validation frames 60-77, raw velodyne, Garg crop, "
             "median scaling, (0.001, 80) m; poses against the lidar poses (`deepv2cd lidar-poses`; the car "
             "stands still in these frames, 1-4 mm a frame, so their translation direction is noise: "
             "`benchmarks/traffic_poses.py` scores the moving frames; rows measured before the lidar poses' pose "
             "graph were scored against the chain of consecutive registrations). "
             "Demo: KITTI clips of DeepV2D's demo folder, warp error with the predicted depth and poses / with "
             "identity poses (< 1 is better), |t_z| / |t| of the neighbours; the clips are read as `deepv2cd "
             "predict` reads them (the size in brackets; rows without one were read at the model's size).", "",
             "| model | SD abs rel | SD AUSE σ / ent. | SD cal. err. | SD rot ° (identity) / t dir ° | real abs rel | "
             "real δ1 | real AUSE σ / ent. / rand. | real cal. err. | real rot ° (identity) | real t dir ° | "
             "demo warp / id. | demo axial |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        sd, real = r["synthdrive_test"], r.get("real_val", {})
        demo = r["demo_clips"]
        warp = " / ".join(_f(d["warp_vs_identity"], 2) for d in demo.values()) or "-"
        sizes = {"x".join(map(str, d["read_at"])) for d in demo.values() if d.get("read_at")}
        warp += f" ({', '.join(sorted(sizes))})" if sizes else ""
        axial = " / ".join(_f(d["axial_mean"], 2) for d in demo.values()) or "-"
        lines.append(
            f"| {name} | {_f(sd['abs_rel'])} | {_f(sd.get('ause_sigma'), 4)} / {_f(sd.get('ause_entropy'), 4)} | "
            f"{_f(sd.get('calibration_error'))} | {_f(sd.get('pose_rot_deg'), 3)} "
            f"({_f(sd.get('pose_identity_rot_deg'), 2)}) / {_f(sd.get('pose_trans_dir_deg'), 2)} | "
            f"{_f(real.get('abs_rel'))} | {_f(real.get('a1'))} | "
            f"{_f(real.get('ause_sigma'), 4)} / {_f(real.get('ause_entropy'), 4)} / {_f(real.get('ause_random'), 4)} | "
            f"{_f(real.get('calibration_error'))} | {_f(real.get('pose_rot_deg'), 2)} "
            f"({_f(real.get('pose_identity_rot_deg'), 2)}) | {_f(real.get('pose_trans_dir_deg'), 1)} | "
            f"{warp} | {axial} |")
    lines += ["", "Calibration (fraction of pixels with |e| <= k sigma; Laplace: 39.3 / 63.2 / 86.5 / 95.0 %):", ""]
    for name, r in rows.items():
        for split in ("synthdrive_test", "real_val"):
            cov = r.get(split, {}).get("coverage")
            if cov:
                lines.append(f"- {name}, {split}: " + " / ".join(f"{100 * v:.1f} %" for v in cov.values())
                             + f"; sigma x {r[split]['sigma_scale']:.2f} would calibrate its median")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", action="append", required=True, metavar="NAME=PATH")
    p.add_argument("--poses-root", default=str(ROOT / "runs" / "kitti_poses"))
    p.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "driving"))
    p.add_argument("--reports", default=None, help="folder for the real frames' eval reports (default: none)")
    add_refine_option(p)
    args = p.parse_args(argv)
    reports = Path(args.reports) if args.reports else None
    if REAL_DRIVE.is_dir():
        ensure_lidar_poses(REAL_DRIVE, args.poses_root)
    return compare(args.checkpoint, Path(args.out),
                   lambda path: evaluate_checkpoint(path, args.poses_root, reports, args.refine_poses), markdown)


if __name__ == "__main__":
    raise SystemExit(main())
