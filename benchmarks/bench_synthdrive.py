"""Rendering speed of SynthDrive: seconds per 5-frame clip (images, dense depth, masks, keyframe lidar).

Goals (a laptop-class CPU core): under 0.3 s at 96 x 320 and under 2 s at 192 x 1088. It renders
``--clips`` clips of the test split at each size, prints the median, the fastest and the slowest
wall-clock time with the goal, the median CPU time of the process (what the clip costs when other
work shares the cores) and the lidar coverage below the horizon, and writes
``benchmarks/results/bench_synthdrive.json``.

    OMP_NUM_THREADS=1 python benchmarks/bench_synthdrive.py
    OMP_NUM_THREADS=1 python benchmarks/bench_synthdrive.py --clips 10 --sizes 64x192 96x320 192x1088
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

from deepv2cd.data.synthdrive import SynthDrive
from deepv2cd.utils.atomic import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "bench_synthdrive.json"
GOALS = {(96, 320): 0.3, (192, 1088): 2.0}


def bench(size: tuple[int, int], clips: int, frames: int) -> dict:
    ds = SynthDrive.split("test", frames=frames, size=size)
    ds.render(0)  # warm-up: imports, allocator
    times, cpu, coverage = [], [], []
    for i in range(clips):
        t0, c0 = time.perf_counter(), time.process_time()
        r = ds.render(i)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        k = r.key
        coverage.append(float((r.lidar[k] > 0)[r.below_horizon[k]].mean()))
    goal = GOALS.get(size)
    med = statistics.median(times)
    return {"size": list(size), "frames": frames, "clips": clips, "median_s": med, "min_s": min(times),
            "max_s": max(times), "cpu_median_s": statistics.median(cpu), "goal_s": goal,
            "meets_goal": None if goal is None else med < goal,
            "lidar_coverage_below_horizon": float(np.mean(coverage))}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--clips", type=int, default=6)
    p.add_argument("--frames", type=int, default=5)
    p.add_argument("--sizes", nargs="+", default=["96x320", "192x1088"])
    p.add_argument("--out", default=str(DEFAULT_OUT))
    args = p.parse_args()
    rows = []
    print(f"{'size':>10} {'median s':>9} {'min s':>7} {'max s':>7} {'cpu s':>7} {'goal s':>7} {'lidar':>6}")
    for text in args.sizes:
        h, w = (int(v) for v in text.lower().split("x"))
        row = bench((h, w), args.clips, args.frames)
        rows.append(row)
        goal = "-" if row["goal_s"] is None else f"{row['goal_s']:.1f}"
        print(f"{text:>10} {row['median_s']:9.3f} {row['min_s']:7.3f} {row['max_s']:7.3f} "
              f"{row['cpu_median_s']:7.3f} {goal:>7} {row['lidar_coverage_below_horizon']:6.1%}")
    record = {"benchmark": "synthdrive_render", "machine": platform.machine(), "python": platform.python_version(),
              "omp_num_threads": os.environ.get("OMP_NUM_THREADS"), "results": rows}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(record, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
