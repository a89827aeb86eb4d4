"""Hand-held indoor video, sharp and motion-blurred: SynthRoom sequences in the TUM RGB-D layout.

Frames of a camera held in the hand are often blurred, and SIFT finds few matches on them; the
five-point poses of ``predict`` then fall back on tracked corners (docs/predict.md, "Five-point
poses"). This benchmark renders SynthRoom sequences at 480 x 640 (``deepv2cd synth --dataset
synthroom``, ``--clips`` sequences of ``--frames`` frames, ``--seed``), writes a copy of them with
every frame motion-blurred (a line kernel of 5-13 pixels in a random direction, seeded), and runs
``deepv2cd eval --data tum-rgbd --frames 3`` on both, for each checkpoint, with the five-point poses
and with the networks' own: the rotation and translation direction errors of the
keyframe-to-neighbour pairs against the truth (the identity poses' rotation beside them), abs rel,
the share of neighbours posed by five-point poses and of those from tracked corners, and, with the
five-point poses, each sequence's chained trajectory (ATE / RPE, evo).

    python benchmarks/blurred_rooms.py --checkpoint NAME=PATH [--checkpoint NAME=PATH ...] \\
        [--clips 4] [--frames 12] [--seed 5] [--work DIR] [--out FILE.json]

Writes ``benchmarks/results/blurred_rooms.json`` by default.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
POSE_SOURCES = ("five-point", "network")


def motion_kernel(length: int, angle: float) -> np.ndarray:
    """``[length, length]`` float32 line kernel at ``angle`` radians, summing to 1."""
    kernel = np.zeros((length, length), np.float32)
    c = (length - 1) / 2
    for t in np.linspace(-c, c, 4 * length):
        kernel[int(round(c + t * np.sin(angle))), int(round(c + t * np.cos(angle)))] = 1.0
    return kernel / kernel.sum()


def blur_sequences(sharp: Path, blurred: Path, seed: int = 0) -> int:
    """Copy the TUM-layout tree ``sharp`` to ``blurred``, every ``rgb/*.png`` motion-blurred; returns the count."""
    import cv2

    shutil.copytree(sharp, blurred)
    rng = np.random.default_rng(seed)
    frames = sorted(blurred.glob("*/rgb/*.png"))
    for f in frames:
        image = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
        kernel = motion_kernel(int(rng.integers(5, 14)), float(rng.uniform(0, np.pi)))
        cv2.imwrite(str(f), cv2.filter2D(image, -1, kernel, borderType=cv2.BORDER_REFLECT))
    return len(frames)


def evaluate(path: str, root: Path, source: str) -> dict:
    """``deepv2cd eval --data tum-rgbd --frames 3`` of one checkpoint on ``root``: the figures above."""
    from deepv2cd.cli import main as cli

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "eval"
        args = ["eval", "--checkpoint", path, "--data", "tum-rgbd", "--root", str(root), "--frames", "3",
                "--out", str(out), "--pose-source", source, "--no-report", "--no-progress"]
        with contextlib.redirect_stdout(io.StringIO()):  # eval's own tables; the row below sums them up
            code = cli(args + ([] if source == "five-point" else ["--no-trajectory"]))
        if code != 0:
            raise SystemExit(f"deepv2cd eval failed on {root} with {path}")
        metrics = json.loads((out / "metrics.json").read_text())
        trajectory = out / "trajectory.json"
        sequences = json.loads(trajectory.read_text())["sequences"] if trajectory.exists() else None
    poses, protocol = metrics["poses"], metrics["protocol"]
    row = {"abs_rel": metrics["depth"]["abs_rel"], "rot_deg": poses["rot_deg"],
           "identity_rot_deg": poses.get("identity_rot_deg"), "trans_dir_deg": poses["trans_dir_deg"],
           "five_point_share": protocol.get("five_point_share"), "tracked_share": protocol.get("tracked_share"),
           "clips": metrics["count"]}
    if sequences is not None:
        row["trajectories"] = {name: {k: r[k] for k in ("ate_m", "ate_scale", "rpe_m", "rpe_deg", "identity_rpe_deg")}
                               for name, r in sequences.items()}
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", action="append", required=True, metavar="NAME=PATH")
    p.add_argument("--clips", type=int, default=4)
    p.add_argument("--frames", type=int, default=12)
    p.add_argument("--seed", type=int, default=5)
    p.add_argument("--work", type=Path, default=None, help="folder for the rendered sequences (default: temporary)")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "blurred_rooms.json")
    args = p.parse_args(argv)
    checkpoints = [c.split("=", 1) if "=" in c else (Path(c).name, c) for c in args.checkpoint]

    from deepv2cd.cli import main as cli
    from deepv2cd.utils.atomic import atomic_write_text

    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        sharp, blurred = work / "sharp", work / "blurred"
        for folder in (sharp, blurred):
            if folder.exists():
                raise SystemExit(f"--work {work}: {folder} exists; give an empty folder")
        with contextlib.redirect_stdout(io.StringIO()):
            code = cli(["synth", "--dataset", "synthroom", "--out", str(sharp), "--clips", str(args.clips),
                        "--frames", str(args.frames), "--seed", str(args.seed), "--size", "480x640"])
        if code != 0:
            raise SystemExit("deepv2cd synth failed")
        blur_sequences(sharp, blurred)
        results = {"sequences": args.clips, "frames": args.frames, "seed": args.seed, "size": [480, 640],
                   "blur": "a line kernel of 5-13 px in a random direction per frame (seed 0)", "models": {}}
        for name, path in checkpoints:
            results["models"][name] = {kind: {source: evaluate(path, root, source) for source in POSE_SOURCES}
                                       for kind, root in (("sharp", sharp), ("blurred", blurred))}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(results, indent=1) + "\n")
    print("model  frames  poses  rot deg (identity)  t dir deg  abs rel  five-point (tracked)")
    for name, kinds in results["models"].items():
        for kind, sources in kinds.items():
            for source, r in sources.items():
                share = "-" if r["five_point_share"] is None else \
                    f"{100 * r['five_point_share']:.0f} % ({100 * (r['tracked_share'] or 0):.0f} %)"
                print(f"{name}  {kind}  {source}  {r['rot_deg']:.3f} ({r['identity_rot_deg']:.2f})  "
                      f"{r['trans_dir_deg']:.1f}  {r['abs_rel']:.3f}  {share}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
