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
        pred = model.predict(images, clip.intrinsics, precision="fp32")
        refined.append(pose_errors(pred.poses[0], clip.poses))
        abs_rel.append(depth_metrics(pred.depth[0], clip.depth, min_depth=lo, max_depth=hi)["abs_rel"])
        plain = model.predict(images, clip.intrinsics, precision="fp32", refine_poses=False)
        network.append(pose_errors(plain.poses[0], clip.poses))
    a, b = summarize_pose_errors(refined), summarize_pose_errors(network)
    return {"rot_deg": a["rot_deg"], "trans_dir_deg": a["trans_dir_deg"], "network_rot_deg": b["rot_deg"],
            "network_trans_dir_deg": b["trans_dir_deg"], "identity_rot_deg": a["identity_rot_deg"],
            "abs_rel": float(torch.tensor(abs_rel).mean())}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", nargs="+", required=True, help="checkpoint paths or shipped models' names")
    p.add_argument("--data", choices=("synthroom", "synthdrive"), default="synthroom")
    p.add_argument("--split", default="test", choices=("train", "val", "test"))
    p.add_argument("--frames", type=int, default=3)
    p.add_argument("--clips", type=int, default=32)
    p.add_argument("--scale", type=int, default=2, help="render the clips at this many times the network's size")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--changes", nargs="+", default=list(CHANGES), choices=list(CHANGES), metavar="CHANGE")
    p.add_argument("--out", type=Path, default=None, help="JSON file for the numbers (default: none)")
    args = p.parse_args(argv)
    if args.scale < 1 or args.frames < 2 or args.clips < 1:
        raise SystemExit(f"--scale, --frames, --clips: expected >= 1, >= 2, >= 1, got "
                         f"{args.scale}, {args.frames}, {args.clips}")
    from deepv2cd.commands.predict import resolve_checkpoint
    from deepv2cd.data.registry import DataRequest, build_dataset
    from deepv2cd.models import DeepV2cD

    results: dict = {}
    with torch.inference_mode():
        for name in args.checkpoint:
            try:
                model = DeepV2cD.from_pretrained(resolve_checkpoint(name)).eval()
            except (FileNotFoundError, ValueError) as exc:
                raise SystemExit(str(exc)) from None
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


if __name__ == "__main__":
    sys.exit(main())
