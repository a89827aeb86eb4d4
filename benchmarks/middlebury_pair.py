"""One real two-view indoor scene with known depth: a Middlebury stereo pair and its disparity.

A rectified stereo pair is two photos of a room taken side by side, the kind of input a user
gives ``predict`` as "two views", with a ground truth that no video benchmark has: a dense
disparity map of the left view. Middlebury's 2006 pairs store their disparities without the
offset that makes them proportional to inverse depth, so the protocol works in disparity up to
an affine map: the predicted inverse depth is fitted to the true disparity by least squares (a
scale, which absorbs the baseline and the metric scale, and a shift, which absorbs the offset),
and the error is the mean absolute difference in pixels over the pixels with a disparity. A
constant depth fits nothing but the mean: its error is the disparity's mean absolute deviation,
the reference a depth map must beat (the ratio is printed; < 1 is better). Each checkpoint runs
with its own poses and with the five-point ones (``pose_source``), and the rotation and
translation direction errors against the rig's (a pure sideways translation) are printed beside.

The frames are Middlebury's "Aloe" (``aloeL.jpg``, ``aloeR.jpg``, ``aloeGT.png``, 1282 x 1110, from
the 2006 data sets; Scharstein and Pal, CVPR 2007). They are not in this repository; Debian and
Ubuntu ship them in the ``opencv-doc`` package, beside the stereo samples of
``benchmarks/stereo_rig.py``. The focal length is the data set's 3740 pixels; the frames are
centre-cropped to the indoor models' 4:3.

    python benchmarks/middlebury_pair.py --pair DIR --checkpoint NAME=PATH [--checkpoint NAME=PATH ...] \\
        [--prefix aloe] [--focal 3740] [--out benchmarks/results/middlebury_pair.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


def read_pair(folder: Path, prefix: str, aspect: float = 4 / 3):
    """Left and right frames ``[H, W, 3]`` uint8 and the left disparity ``[H, W]`` (0 = unknown),
    centre-cropped to ``aspect`` (width / height)."""
    from PIL import Image

    names = [folder / f"{prefix}{s}" for s in ("L.jpg", "R.jpg", "GT.png")]
    missing = [str(n) for n in names if not n.is_file()]
    if missing:
        raise SystemExit(f"--pair {folder}: missing {', '.join(missing)}")
    left, right = (np.asarray(Image.open(n).convert("RGB")) for n in names[:2])
    disparity = np.asarray(Image.open(names[2]).convert("L"), dtype=np.float64)
    if left.shape != right.shape or left.shape[:2] != disparity.shape:
        raise SystemExit(f"--pair {folder}: the frames and the disparity differ in size")
    h, w = disparity.shape
    rows = min(h, int(round(w / aspect)))
    top = (h - rows) // 2
    return left[top:top + rows], right[top:top + rows], disparity[top:top + rows]


def affine_disparity_error(inverse_depth: np.ndarray, disparity: np.ndarray) -> float:
    """Mean absolute error in pixels of ``a * inverse_depth + b`` fitted to ``disparity`` (> 0 only).

    Example:
        >>> d = np.array([[10.0, 20.0], [30.0, 0.0]])
        >>> round(affine_disparity_error(0.01 * (d + 5.0), d), 6)   # inverse depth of an offset disparity
        0.0
    """
    valid = disparity > 0
    A = np.c_[inverse_depth[valid], np.ones(int(valid.sum()))]
    coef, *_ = np.linalg.lstsq(A, disparity[valid], rcond=None)
    return float(np.mean(np.abs(A @ coef - disparity[valid])))


def evaluate(path: str, left, right, disparity, focal: float) -> dict:
    from _compare import load_model  # beside this script

    from deepv2cd.eval.classical import direction_deg, rotation_deg

    h, w = disparity.shape
    K = torch.tensor([focal, focal, (w - 1) / 2, (h - 1) / 2], dtype=torch.float32)
    images = torch.from_numpy(np.stack([left, right])).float().permute(0, 3, 1, 2)
    truth = np.eye(4)
    truth[0, 3] = -1.0  # the right camera sits to the left's right: points move by -x
    model = load_model(path)
    row = {"checkpoint": path}
    for source in ("network", "five-point"):
        with torch.inference_mode():
            pred = model.predict(images, K, keyframe=0, pose_source=source)
        g = pred.poses[0].double().numpy()
        rel = g[1] @ np.linalg.inv(g[0])
        depth = torch.nn.functional.interpolate(pred.depth[None], size=(h, w), mode="bilinear",
                                                align_corners=False)[0, 0].double().numpy()
        row[source] = {"disparity_error_px": affine_disparity_error(1.0 / depth, disparity),
                       "rot_deg": rotation_deg(truth, rel), "trans_dir_deg": direction_deg(rel, truth),
                       "five_point_used": None if pred.five_point is None else pred.five_point[0][0]["used"]}
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--pair", required=True, type=Path, help="folder with PREFIXL.jpg, PREFIXR.jpg, PREFIXGT.png")
    p.add_argument("--prefix", default="aloe")
    p.add_argument("--focal", type=float, default=3740.0, help="focal length in pixels of the frames")
    p.add_argument("--checkpoint", action="append", required=True, metavar="NAME=PATH")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "middlebury_pair.json")
    args = p.parse_args(argv)
    if not args.pair.is_dir():
        raise SystemExit(f"--pair {args.pair}: not a folder")
    from deepv2cd.utils.atomic import atomic_write_text

    left, right, disparity = read_pair(args.pair, args.prefix)
    valid = disparity[disparity > 0]
    constant = float(np.mean(np.abs(valid - valid.mean())))
    result = {"pair": args.prefix, "size": list(disparity.shape), "focal_px": args.focal,
              "constant_depth_error_px": constant, "models": {}}
    print(f"{args.prefix}: {disparity.shape[1]} x {disparity.shape[0]}, a constant depth's disparity error "
          f"{constant:.2f} px")
    print("| model | poses | disparity error px (÷ constant) | rot ° / t dir ° |\n|---|---|---|---|")
    for spec in args.checkpoint:
        name, _, path = spec.rpartition("=")
        name = name or path
        r = result["models"][name] = evaluate(path, left, right, disparity, args.focal)
        for source in ("network", "five-point"):
            v = r[source]
            print(f"| {name} | {source} | {v['disparity_error_px']:.2f} ({v['disparity_error_px'] / constant:.2f}) "
                  f"| {v['rot_deg']:.2f} / {v['trans_dir_deg']:.1f} |", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
