"""Rendering speed of the procedural data sets: seconds per 5-frame clip.

SynthDrive (images, dense depth, masks, keyframe lidar); goals on a laptop-class CPU core: under
0.3 s at 96 x 320 and under 2 s at 192 x 1088. SynthRoom (images, dense depth, masks, keyframe
RGB-D sensor depth); goals: under 0.3 s at 96 x 128 (the cpu-indoor size) and under 2 s at
480 x 640. It renders ``--clips`` clips of the test split at each size, prints the median, the
fastest and the slowest wall-clock time with the goal, the median CPU time of the process (what the
clip costs when other work shares the cores) and the share of keyframe pixels with a lidar or sensor
return, and writes ``benchmarks/results/bench_<dataset>.json``.

    OMP_NUM_THREADS=1 python benchmarks/bench_render.py                       # both data sets
    OMP_NUM_THREADS=1 python benchmarks/bench_render.py --dataset synthdrive --sizes 64x192 96x320 192x1088
    OMP_NUM_THREADS=1 python benchmarks/bench_render.py --dataset synthroom --sizes 96x128 480x640
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from deepv2cd.utils.atomic import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
GOALS = {"synthdrive": {(96, 320): 0.3, (192, 1088): 2.0}, "synthroom": {(96, 128): 0.3, (480, 640): 2.0}}
DEFAULT_SIZES = {"synthdrive": ["96x320", "192x1088"], "synthroom": ["96x128", "480x640"]}


def _test_split(dataset: str, size: tuple[int, int], frames: int):
    if dataset == "synthdrive":
        from deepv2cd.data.synthdrive import SynthDrive

        return SynthDrive.split("test", frames=frames, size=size)
    from deepv2cd.data.synthroom import SynthRoom

    return SynthRoom.split("test", frames=frames, size=size)


def _coverage(dataset: str, r) -> float:
    """Share of the keyframe's pixels the sparse sensor returns (lidar: those below the horizon)."""
    k = r.key
    if dataset == "synthdrive":
        return float((r.lidar[k] > 0)[r.below_horizon[k]].mean())
    return float((r.sensor[k] > 0).mean())


def bench(dataset: str, size: tuple[int, int], clips: int, frames: int) -> dict:
    ds = _test_split(dataset, size, frames)
    ds.render(0)  # warm-up: imports, allocator
    times, cpu, coverage = [], [], []
    for i in range(clips):
        t0, c0 = time.perf_counter(), time.process_time()
        r = ds.render(i)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        coverage.append(_coverage(dataset, r))
    goal = GOALS[dataset].get(size)
    med = statistics.median(times)
    return {"size": list(size), "frames": frames, "clips": clips, "median_s": med, "min_s": min(times),
            "max_s": max(times), "cpu_median_s": statistics.median(cpu), "goal_s": goal,
            "meets_goal": None if goal is None else med < goal, "sensor_coverage": float(np.mean(coverage))}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", choices=("synthdrive", "synthroom", "all"), default="all")
    p.add_argument("--clips", type=int, default=6)
    p.add_argument("--frames", type=int, default=5)
    p.add_argument("--sizes", nargs="+", default=None, help="HEIGHTxWIDTH (default: the data set's two goal sizes)")
    args = p.parse_args()
    for dataset in ("synthdrive", "synthroom") if args.dataset == "all" else (args.dataset,):
        rows = []
        print(f"{dataset}\n{'size':>10} {'median s':>9} {'min s':>7} {'max s':>7} {'cpu s':>7} {'goal s':>7} "
              f"{'sensor':>7}")
        for text in args.sizes or DEFAULT_SIZES[dataset]:
            h, w = (int(v) for v in text.lower().split("x"))
            row = bench(dataset, (h, w), args.clips, args.frames)
            rows.append(row)
            goal = "-" if row["goal_s"] is None else f"{row['goal_s']:.1f}"
            print(f"{text:>10} {row['median_s']:9.3f} {row['min_s']:7.3f} {row['max_s']:7.3f} "
                  f"{row['cpu_median_s']:7.3f} {goal:>7} {row['sensor_coverage']:7.1%}")
        record = {"benchmark": f"{dataset}_render", "machine": platform.machine(),
                  "python": platform.python_version(), "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
                  "sensor_coverage": "lidar: returns below the horizon; synthroom: keyframe pixels with sensor depth",
                  "results": rows}
        out = RESULTS / f"bench_{dataset}.json"
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out, json.dumps(record, indent=2) + "\n")
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
