"""``deepv2cd calibrate``: fit the factor that makes a checkpoint's sigma a calibrated Laplace scale."""

from __future__ import annotations

import argparse
import json

NAME = "calibrate"
HELP = "fit sigma's calibration factor on held-out clips and write a calibrated copy of a checkpoint"
DESCRIPTION = """\
The learned sigma is the scale of the Laplace target distribution of the focal loss, so a calibrated
sigma has half of the depth errors within ln 2 sigma (and 63 % within 1 sigma). Trained sigmas
are usually too wide or too narrow by one factor over the whole image. This command runs the
checkpoint on a data set's validation split (never its test split) with that data set's eval
protocol, takes the median of |e| / sigma over every evaluated pixel divided by ln 2 (the factor
that makes the median right, eval's "sigma_scale"), and writes --out: the same weights with
config.sigma_calibration multiplied by it and the fit recorded in the .json ("sigma_calibration").
The ranking of the pixels (AUSE) does not change; coverage and calibration error do."""
EXAMPLE = """\
examples:
  deepv2cd calibrate --checkpoint runs/my_run/model --data synthdrive --out runs/my_run/model_calibrated
  deepv2cd eval --checkpoint runs/my_run/model_calibrated --data synthdrive --out eval_calibrated"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ..data.registry import DATASETS

    p.add_argument("--checkpoint", required=True, help="checkpoint path (PATH.safetensors and PATH.json)")
    p.add_argument("--data", required=True, choices=sorted(DATASETS), metavar="NAME",
                   help=f"data set: {', '.join(DATASETS)}")
    p.add_argument("--root", default=None, help="data-set root folder (all but synthdrive and synthroom)")
    p.add_argument("--split", default="val", choices=["val", "train"],
                   help="the split to fit on (default: val; the test split is for evaluating the result)")
    p.add_argument("--split-file", default=None, help="a split file of held-out clips instead of the split")
    p.add_argument("--limit", type=int, default=None, help="fit on the first K clips only")
    p.add_argument("--data-option", action="append", default=[], metavar="KEY=VALUE",
                   help="a data-set option, e.g. poses_root=kitti_poses for kitti-raw (repeatable)")
    p.add_argument("--out", required=True, help="the calibrated checkpoint to write (PATH.safetensors + PATH.json)")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:1, ... (default: cpu)")
    p.add_argument("--precision", default="auto", choices=["auto", "fp32", "bf16"],
                   help="network precision; auto: bf16 where the hardware runs it natively (default: auto)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out checkpoint")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    from pathlib import Path

    from ..data.registry import DataRequest, build_dataset
    from ..eval.protocols import protocol_for
    from ..eval.runner import evaluate
    from ..models import DeepV2cD
    from .eval import _device, checkpoint_stem, parse_data_options

    if args.limit is not None and args.limit < 1:
        raise ValueError(f"--limit: expected a positive integer, got {args.limit}")
    stem = checkpoint_stem(args.checkpoint)
    out = Path(args.out).with_suffix("") if Path(args.out).suffix in (".safetensors", ".json") else Path(args.out)
    existing = [q for q in (out.with_name(out.name + ".safetensors"), out.with_name(out.name + ".json")) if q.exists()]
    if existing and not args.overwrite:
        raise FileExistsError(f"--out: {existing[0]} exists (--overwrite replaces it)")
    model = DeepV2cD.from_pretrained(str(stem), device=_device(args.device))
    cfg = model.config
    if not cfg.uncertainty_head:
        raise ValueError(f"--checkpoint: {stem} has no uncertainty head (a DeepV2D model), so no sigma to calibrate")
    request = DataRequest(name=args.data, root=args.root, split=args.split, split_file=args.split_file,
                          frames=cfg.frames, size=(cfg.height, cfg.width), options=parse_data_options(args.data_option))
    try:
        dataset = build_dataset(request)
    except ImportError as exc:
        raise ValueError(f"--data {args.data}: its loader cannot be imported ({exc})") from None
    results = evaluate(model, dataset, protocol_for(args.data), None, limit=args.limit, device=args.device,
                       report=False, progress=not args.no_progress, precision=args.precision)
    cal = results.get("calibration") or {}
    factor = cal.get("sigma_scale")
    if not factor or not factor > 0:
        raise ValueError(f"--data {args.data}: no pixel with ground truth and sigma to fit a calibration on")
    new_factor = cfg.sigma_calibration * factor
    calibrated = model.with_settings(sigma_calibration=new_factor)
    record = dict(model.training_record or {})
    record["sigma_calibration"] = {
        "factor": new_factor, "fitted_factor": factor, "previous_factor": cfg.sigma_calibration,
        "data": args.data, "root": args.root, "split": args.split_file or args.split, "clips": results["count"],
        "rule": "median(|e| / sigma) / ln 2 over every evaluated pixel (eval protocol of the data set)",
        "before": {"calibration_error": cal["calibration_error"], "coverage": cal["coverage"]},
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    calibrated.save(out, record=record)
    print(json.dumps({"checkpoint": str(out), "sigma_calibration": new_factor, "fitted_on": record["sigma_calibration"]
                      ["split"], "clips": results["count"], "calibration_error_before": cal["calibration_error"]},
                     indent=1))
    return 0
