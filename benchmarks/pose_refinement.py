"""The photometric pose refinement's parts, one at a time, and under exposure changes.

Both synthetic data sets lock the exposure for a clip, real cameras do not. For each validation clip
every neighbour's 8-bit levels are scaled by a gain drawn uniformly from ``[1 - s, 1 + s]``
(clipped at 255; the keyframe keeps its own), the model predicts with its own pose refinement off,
and from the same prediction the poses are refined with each variant of
:func:`deepv2cd.geometry.refine_poses_photometric`:

- ``network``: no refinement, the motion network's poses;
- ``plain``: the alignment alone (the Huber norm, no brightness model, every pixel alike);
- ``brightness, no prior``: with the affine brightness change solved freely with the pose;
- ``brightness``: with the brightness change under the default prior;
- ``+ entropy weights``: and the pixels weighed by ``uncertainty_weights(entropy)``;
- ``+ sigma weights``: or by ``uncertainty_weights(sigma / depth)`` (models with the uncertainty
  head);
- ``+ Tukey``: and Tukey's biweight instead of the Huber norm: what ``predict`` runs with the
  default settings (every pixel alike for a model without the uncertainty head).

It prints (and writes to ``--out``) the mean rotation error and translation direction error of the
keyframe-to-neighbour pairs (``deepv2cd.eval.pose_errors``) for each spread ``s``.

    python benchmarks/pose_refinement.py --checkpoint weights/deepv2cd-indoor --data synthroom \\
        [--split val] [--clips 16] [--spread 0 0.08 0.15] [--seed 7] [--scale 1] [--out PATH]

``--scale 2`` renders the clips at twice the network's size: ``predict`` runs the networks at their
size and, by default, aligns the poses at the input's (``ModelConfig.refinement_scale``); each
variant then aligns at the input's size, and a last row aligns at the network's.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]


def variants(with_sigma: bool) -> dict:
    """name -> (settings or None for the network's poses, the pixel weights' source or None)."""
    from dataclasses import replace

    from deepv2cd.geometry import PhotometricRefinement

    huber = PhotometricRefinement(tukey=None)
    out = {"network": (None, None), "plain": (replace(huber, brightness=False), None),
           "brightness, no prior": (replace(huber, brightness_prior=None), None),
           "brightness": (huber, None),
           "+ entropy weights": (huber, "entropy")}
    if with_sigma:
        out["+ sigma weights"] = (huber, "sigma")
    out["+ Tukey"] = (PhotometricRefinement(), "sigma" if with_sigma else None)
    return out


def exposed(images: torch.Tensor, spread: float, gen: torch.Generator) -> torch.Tensor:
    """``[N, 3, H, W]`` with every non-key frame's levels scaled by a gain in ``[1 - spread, 1 + spread]``."""
    gains = 1 + spread * (2 * torch.rand(images.shape[0], generator=gen) - 1)
    gains[0] = 1.0
    return (images * gains[:, None, None, None]).clamp(0, 255)


def run(model, dataset, spread: float, seed: int) -> dict:
    """Mean errors of every variant over ``dataset``; clips larger than the network's size are
    aligned at their own size (one pyramid level more per doubling, as ``predict`` does), and then
    ``predict``'s alignment at the network's size is a row too."""
    from dataclasses import replace

    from deepv2cd.eval.poses import pose_errors, summarize_pose_errors
    from deepv2cd.geometry import refine_poses_photometric, uncertainty_weights
    from deepv2cd.models.refinement import extra_levels

    gen = torch.Generator().manual_seed(seed)
    table = variants(model.config.uncertainty_head)
    net_size = (model.config.height, model.config.width)
    extra = extra_levels(tuple(dataset[0].images.shape[-2:]), net_size)
    at_net_size = model.with_settings(photometric_refinement=True, refinement_scale=1.0) if extra else None
    errors: dict[str, list] = {name: [] for name in table}
    if at_net_size is not None:
        errors["+ Tukey, at the network's size"] = []
    for i in range(len(dataset)):
        clip = dataset[i]
        images = exposed(clip.images, spread, gen)[None]
        K = clip.intrinsics[None]
        pred = model.predict(images, K, refine_poses=False, precision="fp32", pose_source="network")
        sources = {"entropy": pred.entropy, "sigma": None if pred.sigma is None else pred.sigma / pred.depth}
        for name, (settings, source) in table.items():
            if settings is None:
                poses = pred.poses
            else:
                weights = None if source is None else uncertainty_weights(sources[source])
                settings = replace(settings, levels=settings.levels + extra)
                poses = refine_poses_photometric(images, pred.depth, pred.poses, K, settings, weights)[0]
            errors[name].append(pose_errors(poses, clip.poses[None]))
        if at_net_size is not None:
            poses = at_net_size.predict(images, K, precision="fp32", pose_source="network").poses
            errors["+ Tukey, at the network's size"].append(pose_errors(poses, clip.poses[None]))
    out = {}
    for name, errs in errors.items():
        s = summarize_pose_errors(errs)
        out[name] = {"rot_deg": s["rot_deg"], "trans_dir_deg": s["trans_dir_deg"]}
    out["identity_rot_deg"] = summarize_pose_errors(errors["network"])["identity_rot_deg"]
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True, help="a checkpoint path or a shipped model's name")
    p.add_argument("--data", choices=("synthdrive", "synthroom"), required=True)
    p.add_argument("--split", default="val", choices=("train", "val", "test"))
    p.add_argument("--clips", type=int, default=16)
    p.add_argument("--spread", type=float, nargs="+", default=[0.0, 0.08, 0.15])
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--scale", type=int, default=1, help="render the clips at this many times the network's size")
    p.add_argument("--out", type=Path, default=None, help="JSON file for the numbers (default: none)")
    args = p.parse_args(argv)
    if any(not 0 <= s < 1 for s in args.spread):
        raise SystemExit(f"--spread: expected values in [0, 1), got {args.spread}")
    from deepv2cd.commands.predict import resolve_checkpoint
    from deepv2cd.data.registry import DataRequest, build_dataset
    from deepv2cd.models import DeepV2cD

    try:
        model = DeepV2cD.from_pretrained(resolve_checkpoint(args.checkpoint)).eval()
    except (FileNotFoundError, ValueError) as exc:
        raise SystemExit(str(exc)) from None
    cfg = model.config
    if args.scale < 1:
        raise SystemExit(f"--scale: expected >= 1, got {args.scale}")
    size = (cfg.height * args.scale, cfg.width * args.scale)
    data = build_dataset(DataRequest(name=args.data, split=args.split, frames=cfg.frames, size=size,
                                     limit=args.clips))
    print(f"{args.checkpoint} on {args.data} {args.split}, {len(data)} clips of {cfg.frames} frames at "
          f"{size[0]}x{size[1]} (the network's: {cfg.height}x{cfg.width}); neighbour gains uniform in [1 - s, 1 + s]; "
          "rotation ° / translation direction °")
    results = {}
    with torch.inference_mode():
        for spread in args.spread:
            row = results[f"{spread:g}"] = run(model, data, spread, args.seed)
            cells = "  ".join(f"{name}: {v['rot_deg']:.3f} / {v['trans_dir_deg']:.1f}"
                              for name, v in row.items() if isinstance(v, dict))
            print(f"s = {spread:<5g} identity {row['identity_rot_deg']:.3f}  {cells}", flush=True)
    if args.out is not None:
        from deepv2cd.utils.atomic import atomic_write_text

        record = {"checkpoint": args.checkpoint, "data": args.data, "split": args.split, "clips": len(data),
                  "size": list(size), "seed": args.seed, "spreads": results}
        atomic_write_text(args.out, json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
