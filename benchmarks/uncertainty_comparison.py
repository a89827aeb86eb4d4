"""DeepV2cD vs plain DeepV2D on the SynthDrive test split: the paper's comparison, on this machine.

Evaluates two checkpoints trained with the same budget (``configs/cpu-synthdrive.yaml``, the second
with ``--set model.uncertainty_head=false``) with ``deepv2cd eval``'s protocol (dense ground truth,
per-image median scaling, depth in (min_depth, max_depth)) and writes
``benchmarks/results/uncertainty_comparison.json`` and ``.md``.

    python benchmarks/uncertainty_comparison.py \
        --deepv2cd weights/deepv2cd-driving --deepv2d weights/deepv2d-driving
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from deepv2cd.data import SynthDrive
from deepv2cd.eval import evaluate
from deepv2cd.models import DeepV2cD
from deepv2cd.utils.atomic import atomic_write_text

RESULTS = Path(__file__).with_name("results")


def run(path: str, limit: int | None) -> dict:
    model = DeepV2cD.from_pretrained(path).eval()
    cfg = model.config
    data = SynthDrive.split("test", frames=cfg.frames, size=(cfg.height, cfg.width), gt="dense")
    results = evaluate(model, data, "synthdrive", out_dir=None, limit=limit, report=False, progress=True)
    record = model.training_record or {}
    return {
        "checkpoint": path,
        "uncertainty_head": cfg.uncertainty_head,
        "depth": results["depth"],
        "regions": results.get("regions"),
        "ause_abs_rel": {k: v["abs_rel"]["ause"] for k, v in results["sparsification"].items() if isinstance(v, dict)},
        "filtered_80": results.get("filtered", {}).get("80"),
        "poses": results.get("poses"),
        "count": results["count"],
        "training_wall_time_s": record.get("wall_time_s"),
        "training_steps": record.get("steps"),
        "protocol": results["protocol"],
    }


def markdown(rows: list[dict]) -> str:
    lines = [
        "| model | abs rel | sq rel | RMSE | RMSE log | d1 | d2 | d3 | ARE dyn | ARE static "
        "| AUSE sigma | AUSE entropy |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        d = r["depth"]
        reg = r.get("regions") or {}
        dyn = (reg.get("dynamic") or {}).get("abs_rel", float("nan"))
        sta = (reg.get("static") or {}).get("abs_rel", float("nan"))
        a = r["ause_abs_rel"]
        name = "DeepV2cD (uncertainty head)" if r["uncertainty_head"] else "DeepV2D (no head)"
        lines.append(
            f"| {name} | {d['abs_rel']:.4f} | {d['sq_rel']:.4f} | {d['rmse']:.3f} | {d['rmse_log']:.4f} | "
            f"{d['a1']:.3f} | {d['a2']:.3f} | {d['a3']:.3f} | {dyn:.4f} | {sta:.4f} | "
            f"{a.get('sigma', float('nan')):.4f} | {a.get('entropy', float('nan')):.4f} |"
        )
    proto = rows[0]["protocol"]
    lines.append("")
    lines.append("Protocol: " + ", ".join(f"{k}={v}" for k, v in proto.items() if not isinstance(v, (dict, list))))
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--deepv2cd", default="weights/deepv2cd-driving")
    parser.add_argument("--deepv2d", default="weights/deepv2d-driving")
    parser.add_argument("--limit", type=int, default=None, help="first K test clips (default: all 64)")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    rows = [run(args.deepv2cd, args.limit), run(args.deepv2d, args.limit)]
    RESULTS.mkdir(exist_ok=True)
    atomic_write_text(RESULTS / "uncertainty_comparison.json", json.dumps(rows, indent=1, default=float))
    table = markdown(rows)
    atomic_write_text(RESULTS / "uncertainty_comparison.md", table)
    print(table)


if __name__ == "__main__":
    main()
