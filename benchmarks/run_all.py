"""``make bench``: every benchmark of the project, one after the other.

Each script prints its own table and writes its JSON under ``benchmarks/results/`` (or beside
itself). The model benchmark runs the paper preset at 192 x 1088 on the CPU and takes minutes.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

# the shipped models' rows of benchmarks/results/{driving,indoor}.md: the same names, so a run
# refreshes those rows instead of adding others
_SHIPPED_CD = ("DeepV2cD, the same weights with photometric pose refinement (Tukey's norm, brightness model, "
               "pixels weighed by sigma) and sigma calibrated on {data}'s validation split")
_SHIPPED_D = "DeepV2D, the same weights with photometric pose refinement (Tukey's norm, brightness model)"

BENCHMARKS = [
    ("SynthDrive and SynthRoom rendering", ["bench_render.py"]),
    ("model speed, memory and FLOPs", ["bench_model.py"]),
    ("accuracy: DeepV2cD vs DeepV2D on the SynthDrive test split", ["uncertainty_comparison.py"]),
    ("real clips: photometric consistency and camera motion", ["real_clips.py"]),
    ("driving models: SynthDrive test split, the real drive and the KITTI clips",
     ["driving.py", "--checkpoint", f"{_SHIPPED_CD.format(data='SynthDrive')} (shipped deepv2cd-driving)"
                                    "=weights/deepv2cd-driving",
      "--checkpoint", f"{_SHIPPED_D} (shipped deepv2d-driving)=weights/deepv2d-driving"]),
    ("driving poses in dense traffic (the real drive's moving frames)",
     ["traffic_poses.py", "--checkpoint", "weights/deepv2cd-driving", "--checkpoint", "weights/deepv2d-driving"]),
    ("real clips' poses against a classical reference (SIFT + five-point USAC)", ["classical_reference.py"]),
    ("indoor models: SynthRoom test split and the NYU / ScanNet clips",
     ["indoor.py", "--checkpoint", f"{_SHIPPED_CD.format(data='SynthRoom')} (shipped deepv2cd-indoor)"
                                   "=weights/deepv2cd-indoor",
      "--checkpoint", f"{_SHIPPED_D} (shipped deepv2d-indoor)=weights/deepv2d-indoor"]),
    ("indoor models on hand-held video, sharp and motion-blurred (SynthRoom at 480 x 640, TUM layout)",
     ["blurred_rooms.py", "--checkpoint", "deepv2cd-indoor=weights/deepv2cd-indoor",
      "--checkpoint", "deepv2d-indoor=weights/deepv2d-indoor"]),
    ("indoor models on a real two-view scene with metric depth (scikit-image's Middlebury Motorcycle)",
     ["middlebury_pair.py", "--motorcycle", "--checkpoint", "deepv2cd-indoor=weights/deepv2cd-indoor",
      "--checkpoint", "deepv2d-indoor=weights/deepv2d-indoor"]),
]


def main() -> int:
    failed = []
    for title, (script, *args) in BENCHMARKS:
        print(f"\n=== {title} ({script}) ===", flush=True)
        code = subprocess.call([sys.executable, str(HERE / script), *args], cwd=ROOT)
        if code != 0:
            failed.append(script)
    if failed:
        print(f"\nfailed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
