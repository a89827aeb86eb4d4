"""Poses and depth when the frames change as a real camera's do: exposure from frame to frame, blur.

SynthDrive and SynthRoom lock the exposure for a clip and render sharp frames; a hand-held
camera's auto exposure follows the view, and its shake blurs the frames. For each test clip every
frame (the keyframe too) is changed the same way for every model:

- ``clean``: as rendered;
- ``gain s``: each frame's 8-bit levels scaled by its own gain, uniform in ``[1 - s, 1 + s]``
  (clipped at 255);
- ``blur k``: each frame blurred along a line of ``k`` pixels at a random angle (kornia's
  ``motion_blur``, centred, so the geometry is unchanged);
- ``blur k + gain s``: both.

The clips are rendered at ``--scale`` times the network's size (``predict`` runs the networks at
their size and aligns the poses at up to ``refinement_scale`` times it). It prints, per model and
change, the rotation error and translation direction error of the keyframe-to-neighbour pairs
(``deepv2cd.eval.pose_errors``) of ``predict``'s poses and of the motion network's alone
(``refine_poses=False``), and the depth's abs rel (median-scaled, the depth range of ``eval``'s protocol).

    python benchmarks/frame_changes.py --checkpoint weights/deepv2cd-indoor [more checkpoints] \\
        [--data synthroom] [--frames 3] [--clips 32] [--scale 2] [--seed 0] [--out PATH]

With ``--real nyu_0 scannet_0`` it runs on those clips of ``../shared/data/real`` instead (their
first ``--frames`` frames, read as ``predict`` reads them; no ground truth): the gains change the
frames the model sees, and the warp error is measured on the frames as recorded, over identity
poses' and over a constant depth's (``deepv2cd.predict.photometric_error``), clean and for
``--trials`` draws of each gain.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

CHANGES = {"clean": (0, 0.0), "gain 0.05": (0, 0.05), "gain 0.15": (0, 0.15), "blur 5": (5, 0.0),
           "blur 9": (9, 0.0), "blur 9 + gain 0.15": (9, 0.15)}


def changed(images: torch.Tensor, blur_px: int, gain: float, gen: torch.Generator) -> torch.Tensor:
    """``[N, 3, H, W]`` with each frame blurred over ``blur_px`` pixels (0: not) and scaled by its own gain."""
    from kornia.filters import motion_blur

    out = []
    for frame in images:
        angle = float(180 * torch.rand((), generator=gen))
        factor = 1 + gain * float(2 * torch.rand((), generator=gen) - 1)
        x = motion_blur(frame[None], blur_px, angle, 0.0)[0] if blur_px >= 3 else frame
        out.append((x * factor).clamp(0, 255))
    return torch.stack(out)


def run(model, dataset, data: str, blur_px: int, gain: float, seed: int) -> dict:
    """Mean errors over ``dataset`` of ``predict``'s poses, the motion network's and the depth."""
    from deepv2cd.eval.metrics import depth_metrics
    from deepv2cd.eval.poses import pose_errors, summarize_pose_errors
    from deepv2cd.eval.protocols import PROTOCOLS

    gen = torch.Generator().manual_seed(seed)  # the same changes for every model
    lo, hi = PROTOCOLS[data].min_depth, PROTOCOLS[data].max_depth
    refined, network, abs_rel = [], [], []
    for i in range(len(dataset)):
        clip = dataset[i]
        images = changed(clip.images, blur_px, gain, gen)
        pred = model.predict(images, clip.intrinsics, precision="fp32", pose_source="network")
        refined.append(pose_errors(pred.poses[0], clip.poses))
        abs_rel.append(depth_metrics(pred.depth[0], clip.depth, min_depth=lo, max_depth=hi)["abs_rel"])
        plain = model.predict(images, clip.intrinsics, precision="fp32", refine_poses=False,
                              pose_source="network")
        network.append(pose_errors(plain.poses[0], clip.poses))
    a, b = summarize_pose_errors(refined), summarize_pose_errors(network)
    return {"rot_deg": a["rot_deg"], "trans_dir_deg": a["trans_dir_deg"], "network_rot_deg": b["rot_deg"],
            "network_trans_dir_deg": b["trans_dir_deg"], "identity_rot_deg": a["identity_rot_deg"],
            "abs_rel": float(torch.tensor(abs_rel).mean())}


def load(name: str):
    """A checkpoint (a path, with or without its suffix) in eval mode; a clear exit when it cannot be read."""
    from deepv2cd.commands.predict import resolve_checkpoint
    from deepv2cd.models import DeepV2cD

    try:
        return DeepV2cD.from_pretrained(resolve_checkpoint(name)).eval()
    except (FileNotFoundError, ValueError) as exc:
        raise SystemExit(str(exc)) from None


def run_real(model, folder_path: Path, frames: int, gain: float, trials: int, seed: int) -> dict:
    """Warp ratios of a real clip's frames as recorded, with depth and poses predicted from changed frames."""
    from real_clips import read_as_predict  # beside this script

    from deepv2cd.predict import photometric_error

    folder = read_as_predict(model, folder_path)[0]  # the networks' poses (pose_source="network")
    images = folder.images()[:frames]
    gen = torch.Generator().manual_seed(seed)
    ratios = []
    for _ in range(trials if gain > 0 else 1):
        pred = model.predict(changed(images, 0, gain, gen), folder.intrinsics, keyframe=0,
                             pose_source="network")
        photo = photometric_error(images, pred.depth[0], pred.poses[0], folder.intrinsics, keyframe=0)
        ratios.append((photo["predicted"] / photo["identity"], photo["predicted"] / photo["constant_depth"]))
    r = torch.tensor(ratios)
    return {"size": list(folder.size), "frames": len(images), "warp_vs_identity": r[:, 0].tolist(),
            "warp_vs_constant_depth": r[:, 1].tolist()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", nargs="+", required=True, help="checkpoint paths, e.g. weights/deepv2cd-indoor")
    p.add_argument("--data", choices=("synthroom", "synthdrive"), default="synthroom")
    p.add_argument("--split", default="test", choices=("train", "val", "test"))
    p.add_argument("--frames", type=int, default=3)
    p.add_argument("--clips", type=int, default=32)
    p.add_argument("--scale", type=int, default=2, help="render the clips at this many times the network's size")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--changes", nargs="+", default=list(CHANGES), choices=list(CHANGES), metavar="CHANGE")
    p.add_argument("--out", type=Path, default=None, help="JSON file for the numbers (default: none)")
    p.add_argument("--real", nargs="+", default=None, metavar="CLIP",
                   help="clips of ../shared/data/real to run on instead (gains only), e.g. nyu_0 scannet_0")
    p.add_argument("--trials", type=int, default=3, help="with --real: draws of each gain")
    args = p.parse_args(argv)
    if args.scale < 1 or args.frames < 2 or args.clips < 1:
        raise SystemExit(f"--scale, --frames, --clips: expected >= 1, >= 2, >= 1, got "
                         f"{args.scale}, {args.frames}, {args.clips}")
    from deepv2cd.data.registry import DataRequest, build_dataset

    results: dict = {}
    if args.real is not None:
        return main_real(args)
    with torch.inference_mode():
        for name in args.checkpoint:
            model = load(name)
            cfg = model.config
            size = (cfg.height * args.scale, cfg.width * args.scale)
            data = build_dataset(DataRequest(name=args.data, split=args.split, frames=args.frames, size=size,
                                             limit=args.clips))
            print(f"{name} on {args.data} {args.split}, {len(data)} clips of {args.frames} frames at "
                  f"{size[0]}x{size[1]}; rotation ° / translation direction ° (predict, motion network alone), "
                  "abs rel", flush=True)
            rows = results[name] = {}
            for change in args.changes:
                blur_px, gain = CHANGES[change]
                r = rows[change] = run(model, data, args.data, blur_px, gain, args.seed)
                print(f"  {change:20s} {r['rot_deg']:.3f} / {r['trans_dir_deg']:.1f}   network "
                      f"{r['network_rot_deg']:.3f} / {r['network_trans_dir_deg']:.1f}   identity "
                      f"{r['identity_rot_deg']:.2f}   abs rel {r['abs_rel']:.3f}", flush=True)
    if args.out is not None:
        from deepv2cd.utils.atomic import atomic_write_text

        record = {"data": args.data, "split": args.split, "frames": args.frames, "clips": args.clips,
                  "scale": args.scale, "seed": args.seed, "models": results}
        atomic_write_text(args.out, json.dumps(record, indent=1) + "\n")
    return 0


def main_real(args) -> int:
    """``--real``: the gains on real clips, the warp measured on the frames as recorded."""
    root = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"
    missing = [c for c in args.real if not (root / c).is_dir()]
    if missing:
        raise SystemExit(f"--real: no clip {', '.join(missing)} in {root}")
    gains = sorted({CHANGES[c][1] for c in args.changes if CHANGES[c][0] == 0})
    results: dict = {}
    with torch.inference_mode():
        for name in args.checkpoint:
            model = load(name)
            rows = results[name] = {}
            for clip in args.real:
                for gain in gains:
                    r = rows[f"{clip}, gain {gain:g}"] = run_real(model, root / clip, args.frames, gain, args.trials,
                                                                  args.seed)
                    print(f"{name} {clip} ({r['frames']} frames at {r['size'][0]}x{r['size'][1]}) gain +-{gain:g}: "
                          "warp / identity's " + ", ".join(f"{v:.3f}" for v in r["warp_vs_identity"])
                          + "; / a constant depth's " + ", ".join(f"{v:.3f}" for v in r["warp_vs_constant_depth"]),
                          flush=True)
    if args.out is not None:
        from deepv2cd.utils.atomic import atomic_write_text

        record = {"real": args.real, "frames": args.frames, "trials": args.trials, "seed": args.seed,
                  "models": results}
        atomic_write_text(args.out, json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
