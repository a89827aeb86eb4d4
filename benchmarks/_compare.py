"""What the model-comparison benchmarks (``driving.py``, ``indoor.py``) share: loading a checkpoint,
the depth block of an evaluation, number formatting, and the NAME=PATH loop that merges its rows into
``OUT.json`` / ``OUT.md``."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path

METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")


def load_model(path: str, refine_poses: bool | None = None):
    """A checkpoint in eval mode; ``refine_poses`` (None: the checkpoint's setting) sets its
    ``photometric_refinement``, so every ``predict`` of the benchmark runs with or without it."""
    from deepv2cd.models import DeepV2cD

    model = DeepV2cD.from_pretrained(path).eval()
    return model if refine_poses is None else model.with_settings(photometric_refinement=refine_poses)


def add_refine_option(parser) -> None:
    """``--refine-poses`` / ``--no-refine-poses`` (default: each checkpoint's own setting)."""
    import argparse

    parser.add_argument("--refine-poses", action=argparse.BooleanOptionalAction, default=None,
                        help="photometric pose refinement on or off (default: each checkpoint's setting)")


def depth_block(results: dict, orders: tuple[str, ...] = ("sigma", "entropy", "random")) -> dict:
    """The seven depth metrics, the AUSE of each ranking in ``orders``, sigma's calibration, the count."""
    sparse = results["sparsification"]
    out = {k: results["depth"][k] for k in METRICS}
    for name in orders:
        if sparse.get(name):
            out[f"ause_{name}"] = sparse[name]["abs_rel"]["ause"]
    cal = results.get("calibration") or {}
    if cal:
        out["calibration_error"] = cal["calibration_error"]
        out["sigma_scale"] = cal["sigma_scale"]
    out["images"] = results["count"]
    return out


def f(v, digits=3) -> str:
    """A table cell: ``v`` to ``digits`` decimals, ``-`` for none."""
    return "-" if v is None else f"{v:.{digits}f}"


def compare(checkpoints: list[str], out: Path, evaluate: Callable[[str], dict], markdown: Callable[[dict], str]) -> int:
    """Evaluate every ``NAME=PATH``, merge the rows into ``out.json`` (earlier rows of other names stay)
    and write ``out.md``; prints the tables."""
    from deepv2cd.utils.atomic import atomic_write_text

    rows = {}
    previous = json.loads(out.with_suffix(".json").read_text()) if out.with_suffix(".json").is_file() else {}
    for item in checkpoints:
        name, _, path = item.partition("=")
        if not path:
            raise SystemExit(f"--checkpoint: expected NAME=PATH, got {item!r}")
        rows[name] = evaluate(path)
        print(f"{name}: " + json.dumps({k: v for k, v in rows[name].items() if k != "checkpoint"}), file=sys.stderr)
    merged = {**previous.get("models", {}), **rows}
    atomic_write_text(out.with_suffix(".json"), json.dumps({"models": merged}, indent=1) + "\n")
    atomic_write_text(out.with_suffix(".md"), markdown(merged))
    print(markdown(merged))
    return 0


def ensure_lidar_poses(drive_root: Path, poses_root: str | Path) -> None:
    """Write the real drive's lidar poses under ``poses_root`` (as ``deepv2cd lidar-poses --out``) unless
    they are there, registered with today's settings: about 75 s, once."""
    from dataclasses import asdict

    from deepv2cd.data.kitti_lidar_poses import find_drives, lidar_pose_file, write_lidar_poses
    from deepv2cd.data.lidar_odometry import RegistrationConfig

    for drive in find_drives(drive_root):
        out = Path(poses_root) / drive.parent.name / drive.name
        pose_file = lidar_pose_file(out)
        report = pose_file.with_suffix(".json")
        if not pose_file.is_file():
            print(f"{out}: no lidar poses yet, registering the drive's scans", file=sys.stderr)
        elif not report.is_file() or json.loads(report.read_text()).get("config") != asdict(RegistrationConfig()):
            # older poses (the chain of consecutive registrations alone) would be a weaker reference
            print(f"{out}: lidar poses of other registration settings, registering the drive's scans again",
                  file=sys.stderr)
        else:
            continue
        write_lidar_poses(drive, out_dir=out, verbose=False)
