"""``deepv2cd demo``: one SynthDrive clip through the shipped checkpoint, compared with its ground truth."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from .predict import DEFAULT_CHECKPOINT, model_summary, pick_device, resolve_checkpoint

NAME = "demo"
HELP = "render a SynthDrive clip, predict it and compare with the ground truth"
DESCRIPTION = """\
Render one clip of SynthDrive (the embedded procedural driving data set: dense depth, poses and
moving-object masks are known), run the checkpoint on it and write into --out everything
'deepv2cd predict' writes (depth, sigma, entropy, point cloud, poses, index.html) plus the comparison
with the ground truth: the ground-truth depth, an error map, the depth metrics (median-scaled and
metric, on static and moving pixels), the pose errors and the sparsification curves of sigma and
entropy. When the checkpoint does not exist the demo still runs, on an untrained cpu-preset model,
and says so. A previous demo folder at --out is replaced."""
EXAMPLE = """\
examples:
  deepv2cd demo
  deepv2cd demo --out demo_out --checkpoint weights/deepv2cd-driving --seed 3"""

MARKER = ".deepv2cd-demo"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="demo_out", help="output folder (default: demo_out)")
    p.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT,
                   help=f"checkpoint path, with or without .safetensors (default: {DEFAULT_CHECKPOINT})")
    p.add_argument("--seed", type=int, default=0, help="which SynthDrive clip to render (default: 0)")
    p.add_argument("--frames", type=int, default=None, help="clip length (default: the model's)")
    p.add_argument("--iterations", type=int, default=None, help="coupled iterations (default: the model's)")
    p.add_argument("--keep", type=float, default=100.0, help="keep the X%% most certain pixels in the point cloud")
    p.add_argument("--device", default="auto", help="cpu, cuda, ... (default: cuda when available)")
    p.add_argument("--precision", default="auto", choices=["auto", "fp32", "bf16"],
                   help="network precision; auto: bf16 where the hardware runs it natively (default: auto)")
    p.add_argument("--refine-poses", action=argparse.BooleanOptionalAction, default=None,
                   help="refine the poses by direct photometric alignment through the final depth "
                        "(default: the model's setting, on for the shipped models)")
    p.add_argument("--compile", action="store_true",
                   help="torch.compile the convolutional layers (slow first call; off by default)")
    p.add_argument("--overwrite", action="store_true", help="replace --out even when it is not a demo folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def build_model(checkpoint: str, device) -> tuple[object, bool, str, list[str]]:
    """The checkpoint's model, or an untrained cpu-preset model (with a warning) when it does not exist.

    Returns:
        ``(model, trained, description of the weights, warnings)``.
    """
    import torch

    from ..models import DeepV2cD, ModelConfig

    try:
        path = resolve_checkpoint(checkpoint)
    except FileNotFoundError as exc:
        note = (f"no trained checkpoint ({exc}); using an UNTRAINED cpu-preset model with random weights, so "
                "the depth, uncertainty and poses below are not meaningful. Train one with 'deepv2cd train' "
                "or get the shipped weights/deepv2cd-driving.")
        torch.manual_seed(0)
        model = DeepV2cD(ModelConfig.preset("cpu"))
        return model.to(device).eval(), False, "untrained cpu preset (random weights, seed 0)", [note]
    model = DeepV2cD.from_pretrained(str(path))
    return model.to(device).eval(), True, str(path), []


def make_clip(config, frames: int, seed: int):
    """One SynthDrive clip at the model's size: ``Clip`` with images, intrinsics, poses, dense depth, dynamic."""
    from ..data.synthdrive import SynthDrive

    dataset = SynthDrive(num_clips=1, frames=frames, size=(config.height, config.width), seed=seed, gt="dense")
    return dataset[0]


def _demo_folder(out: Path, overwrite: bool) -> bool:
    """Whether ``out`` may be replaced; raise when it holds something else."""
    if not out.exists():
        return False
    if out.is_dir() and (not any(out.iterdir()) or (out / MARKER).exists() or overwrite):
        return True
    raise FileExistsError(f"{out}: exists and is not a previous demo output (choose another --out or --overwrite)")


def run(args) -> int:
    from ..io.ground_truth import compare_with_ground_truth
    from ..io.page import write_index
    from ..models.precision import resolve_precision
    from ..predict import Window, pose_refinement_used, predict_sequence
    from ..utils.atomic import atomic_directory, atomic_write_text

    start = time.perf_counter()
    for name in ("frames", "iterations"):
        value = getattr(args, name)
        if value is not None and value < (2 if name == "frames" else 1):
            raise ValueError(f"--{name}: expected an integer >= {2 if name == 'frames' else 1}, got {value}")
    if not 0.0 <= args.keep <= 100.0:
        raise ValueError(f"--keep: expected a percentage in [0, 100], got {args.keep}")
    out = Path(args.out)
    replace = _demo_folder(out, args.overwrite)
    device = pick_device(args.device)
    model, trained, weights, notes = build_model(args.checkpoint, device)
    if args.compile:
        model.compile_networks()
    for n in notes:
        print(f"warning: {n}", file=sys.stderr)
    cfg = model.config
    frames = args.frames or int(cfg.frames)
    clip = make_clip(cfg, frames, args.seed)
    n = clip.images.shape[0]
    # A Clip holds the keyframe first; predict the frames in time order, as a user's video would be.
    meta = clip.meta if isinstance(clip.meta, dict) else {}
    order = [int(i) for i in meta.get("frame_ids", range(n))]
    if sorted(order) != list(range(n)):
        order = list(range(n))
    in_time = sorted(range(n), key=lambda i: order[i])
    keyframe = order[0]
    names = [f"frame_{t}" for t in range(n)]
    print(f"demo: SynthDrive clip (seed {args.seed}, {n} frames, {cfg.height} x {cfg.width}) on {device}",
          file=sys.stderr)

    precision = resolve_precision(args.precision, device)
    with atomic_directory(out, overwrite=replace) as tmp:
        (tmp / MARKER).write_text("deepv2cd demo output; 'deepv2cd demo' may replace this folder\n")
        result = predict_sequence(model, clip.images[in_time], clip.intrinsics, tmp,
                                  [Window(tuple(range(n)), keyframe)], names, [float(t) for t in range(n)],
                                  iterations=args.iterations, keep=args.keep, progress=not args.no_progress,
                                  keep_results=True, precision=precision, refine_poses=args.refine_poses)
        prediction = result.pop("results")[0]
        # back to the clip's order (keyframe first) for the comparison with its ground-truth poses
        prediction = dataclasses.replace(prediction, poses=prediction.poses[order])
        section, metrics = compare_with_ground_truth(tmp, prediction, clip)
        seconds = time.perf_counter() - start
        summary = {
            "kind": "demo",
            "title": "deepv2cd demo: a SynthDrive clip" + ("" if trained else " (UNTRAINED model)"),
            "warnings": notes,
            "input": {"source": f"SynthDrive(num_clips=1, frames={n}, size=({cfg.height}, {cfg.width}), "
                                f"seed={args.seed}, gt='dense')[0]",
                      "kind": "synthdrive", "frames": n, "size": [cfg.height, cfg.width],
                      "intrinsics": [round(v, 4) for v in clip.intrinsics.tolist()], "intrinsics_source": "renderer",
                      "names": names},
            "model": model_summary(model, weights, trained),
            "options": {"frames": n, "stride": "one clip", "keyframe": keyframe,
                        "iterations": args.iterations or getattr(cfg, "iterations", None), "mode": "keyframe",
                        "keep": args.keep, "precision": precision,
                        "pose_refinement": pose_refinement_used(model, args.refine_poses)},
            "metrics": metrics,
            "seconds": round(seconds, 2),
            **result,
        }
        atomic_write_text(tmp / "metrics.json", json.dumps(metrics, indent=1))
        atomic_write_text(tmp / "summary.json", json.dumps(summary, indent=1))
        write_index(tmp, summary, sections=[section])
    kf = result["keyframes"][0]
    m = metrics["depth"]["median"]
    print(f"open {out / 'index.html'}")
    print(f"  depth:      {out / kf['files']['depth_color']}  (16-bit mm: {out / kf['files']['depth_png']})")
    if "sigma_color" in kf["files"]:
        print(f"  sigma:      {out / kf['files']['sigma_color']}")
    print(f"  error map:  {out / 'ground_truth' / 'error_abs_rel.png'}")
    print(f"  sparsification: {out / 'ground_truth' / 'sparsification.png'}")
    print(f"  metrics:    {out / 'metrics.json'}  (abs rel {m['abs_rel']:.3f}, a1 {m['a1']:.3f}, median-scaled)")
    print(f"  point cloud: {out / kf['files']['ply']}; trajectory: {out / 'trajectory_kitti.txt'}")
    if not trained:
        print("  (untrained model: see the warning above)")
    print(f"demo: done in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    return 0
