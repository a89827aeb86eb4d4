"""Two real views with a known relative pose: the pairs of a calibrated stereo rig.

A stereo rig's left and right frames are a real two-view scene whose relative pose is known
exactly from its calibration, and a wide baseline: the kind of pair a user gives ``predict`` when
the two views are photos, not consecutive video frames. This benchmark calibrates the rig from
its own chessboard views (OpenCV: each camera, then the pair with the intrinsics fixed), undistorts
every frame into one pinhole camera (the two cameras' mean intrinsics), and runs each checkpoint
on every pair, both ways (left as keyframe, then right). It reports the rotation error of the
predicted relative pose against the calibrated one (with the rig's own rotation: the identity
poses' error) and the translation direction error, with and without the photometric pose
refinement, from the motion network's poses and from the five-point ones (``pose_source``).

The frames are OpenCV's stereo calibration samples (``left01.jpg`` .. ``right14.jpg``, a 9 x 6
chessboard held in front of a room, 640 x 480, grey). They are not in this repository; Debian and
Ubuntu ship them in the ``opencv-doc`` package (``apt-get download opencv-doc``, then
``dpkg-deb -x opencv-doc_*.deb DIR``; the frames are in ``DIR/usr/share/doc/opencv-doc/examples/data``).
Any folder of ``leftNN`` / ``rightNN`` pairs of a rig with a 9 x 6 chessboard in every frame works.

    python benchmarks/stereo_rig.py --pairs DIR --checkpoint NAME=PATH [--checkpoint NAME=PATH ...] \\
        [--out benchmarks/results/stereo_rig]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
PATTERN = (9, 6)  # inner corners of OpenCV's sample chessboard


def _cv2():
    try:
        import cv2
    except ImportError:
        raise SystemExit("stereo_rig.py needs OpenCV: pip install opencv-python-headless") from None
    return cv2


def calibrate_rig(folder: Path) -> dict:
    """Both cameras' intrinsics and distortion, and the right camera's pose in the left's frame,
    from the chessboard in every ``leftNN`` / ``rightNN`` pair of ``folder``."""
    cv2 = _cv2()
    lefts = sorted(folder.glob("left[0-9]*.jpg")) + sorted(folder.glob("left[0-9]*.png"))
    board = np.zeros((PATTERN[0] * PATTERN[1], 3), np.float32)
    board[:, :2] = np.mgrid[0:PATTERN[0], 0:PATTERN[1]].T.reshape(-1, 2)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-4)
    objects, corners_l, corners_r, pairs = [], [], [], []
    for left in lefts:
        right = left.with_name("right" + left.name[len("left"):])
        if not right.is_file():
            continue
        a, b = cv2.imread(str(left), cv2.IMREAD_GRAYSCALE), cv2.imread(str(right), cv2.IMREAD_GRAYSCALE)
        ok_a, ca = cv2.findChessboardCorners(a, PATTERN)
        ok_b, cb = cv2.findChessboardCorners(b, PATTERN)
        if not (ok_a and ok_b):
            continue
        objects.append(board)
        corners_l.append(cv2.cornerSubPix(a, ca, (11, 11), (-1, -1), crit))
        corners_r.append(cv2.cornerSubPix(b, cb, (11, 11), (-1, -1), crit))
        pairs.append((left.name, a, b))
    if len(pairs) < 3:
        raise SystemExit(f"--pairs {folder}: found the {PATTERN[0]} x {PATTERN[1]} chessboard in {len(pairs)} "
                         f"left/right pairs; calibrating the rig needs at least 3")
    size = pairs[0][1].shape[::-1]
    _, K1, d1, _, _ = cv2.calibrateCamera(objects, corners_l, size, None, None)
    _, K2, d2, _, _ = cv2.calibrateCamera(objects, corners_r, size, None, None)
    rms, K1, d1, K2, d2, R, T, _, _ = cv2.stereoCalibrate(objects, corners_l, corners_r, K1, d1, K2, d2, size,
                                                          flags=cv2.CALIB_FIX_INTRINSIC)
    K = (K1 + K2) / 2
    K[0, 1] = 0.0
    right_from_left = np.eye(4)
    right_from_left[:3, :3], right_from_left[:3, 3] = R, T.ravel()
    frames = []
    for name, a, b in pairs:  # both into one pinhole camera K: the model takes one for the clip
        frames.append((name, *(cv2.remap(img, *cv2.initUndistortRectifyMap(Kc, dc, None, K, size, cv2.CV_32FC1),
                                         cv2.INTER_LINEAR) for img, Kc, dc in ((a, K1, d1), (b, K2, d2)))))
    return {"K": K, "right_from_left": right_from_left, "rms_px": float(rms), "frames": frames,
            "rotation_deg": float(np.degrees(np.linalg.norm(cv2.Rodrigues(R)[0]))), "size": size}


VARIANTS = (("motion_network", "network", False), ("refined", "network", True),
            ("five_point", "five-point", False), ("five_point_refined", "five-point", True))


def evaluate_checkpoint(path: str, rig: dict) -> dict:
    """Rotation and translation direction errors of ``path`` on every pair both ways, for each of
    :data:`VARIANTS`: the motion network's poses or the five-point ones, with the refinement or without."""
    from _compare import load_model  # beside this script

    from deepv2cd.eval.classical import direction_deg, rotation_deg

    K = rig["K"]
    intrinsics = torch.tensor([K[0, 0], K[1, 1], K[0, 2], K[1, 2]], dtype=torch.float32)
    row = {"checkpoint": path}
    for name, source, refine in VARIANTS:
        model = load_model(path, refine)
        rot, direction, used = [], [], []
        for _, left, right in rig["frames"]:
            for key, other, truth in ((left, right, rig["right_from_left"]),
                                      (right, left, np.linalg.inv(rig["right_from_left"]))):
                images = torch.from_numpy(np.stack([key, other])).float()[:, None].expand(2, 3, *key.shape)
                with torch.inference_mode():
                    pred = model.predict(images, intrinsics, keyframe=0, pose_source=source)
                g = pred.poses[0].double().numpy()
                rel = g[1] @ np.linalg.inv(g[0])  # keyframe camera -> the other camera
                rot.append(rotation_deg(truth, rel))
                direction.append(direction_deg(rel, truth))
                used += [r["used"] for r in (pred.five_point or [[]])[0]]
        row[name] = {"rot_deg": float(np.mean(rot)), "rot_deg_median": float(np.median(rot)),
                     "trans_dir_deg": float(np.mean(direction)),
                     "trans_dir_deg_median": float(np.median(direction)), "pairs": len(rot),
                     "five_point_share": float(np.mean(used)) if used else None}
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--pairs", required=True, type=Path, help="folder of leftNN / rightNN chessboard pairs")
    p.add_argument("--checkpoint", action="append", required=True, metavar="NAME=PATH")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "stereo_rig")
    args = p.parse_args(argv)
    if not args.pairs.is_dir():
        raise SystemExit(f"--pairs {args.pairs}: not a folder")
    rig = calibrate_rig(args.pairs)
    result = {"rig": {"pairs": len(rig["frames"]), "size": list(rig["size"]), "rms_px": rig["rms_px"],
                      "rotation_deg": rig["rotation_deg"],
                      "baseline_direction": (rig["right_from_left"][:3, 3]
                                             / np.linalg.norm(rig["right_from_left"][:3, 3])).round(4).tolist()},
              "models": {}}
    print(f"rig: {len(rig['frames'])} pairs, reprojection {rig['rms_px']:.2f} px, the cameras turned by "
          f"{rig['rotation_deg']:.2f} deg")
    lines = ["| model | motion network: rot ° (median) / t dir ° (median) | with refinement | five-point poses "
             "| five-point, then refinement (the default) |", "|---|---|---|---|---|"]
    for spec in args.checkpoint:
        name, _, path = spec.rpartition("=")
        name = name or path
        r = result["models"][name] = evaluate_checkpoint(path, rig)
        cells = [f"{r[k]['rot_deg']:.2f} ({r[k]['rot_deg_median']:.2f}) / {r[k]['trans_dir_deg']:.1f} "
                 f"({r[k]['trans_dir_deg_median']:.1f})" for k, *_ in VARIANTS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    from deepv2cd.utils.atomic import atomic_write_text

    atomic_write_text(args.out.with_suffix(".json"), json.dumps(result, indent=2) + "\n")
    shares = [m["five_point"]["five_point_share"] for m in result["models"].values()]
    share = ", ".join("-" if v is None else f"{100 * v:.0f} %" for v in shares) + " of the pairs"
    header = ("# A real stereo rig\n\n"
              f"Real stereo pairs with a calibrated relative pose ({len(rig['frames'])} pairs of OpenCV's stereo "
              f"samples, both ways; the cameras turn by {rig['rotation_deg']:.2f}° (identity poses' error), the "
              f"baseline is sideways). Five-point poses: SIFT matches and five-point RANSAC on the 640 x 480 "
              f"frames, scaled by the network's depth, where reliable ({share}):\n\n")
    atomic_write_text(args.out.with_suffix(".md"), header + "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
