"""Speed, memory and FLOPs of the DeepV2cD networks: the baseline for later speed work.

For each preset (``paper`` at 192 x 1088, ``cpu`` at 64 x 192; N = 5 frames, batch 1, random
weights and images) it measures, in inference mode:

- one forward pass of the depth network, of the motion network (3 Flow-SE3 updates), and a full
  ``predict`` with 5 iterations: median wall seconds over ``--repeats`` runs (and median CPU
  seconds of all threads, steadier on a shared machine) and the peak resident memory of the
  process during that measurement (Linux: VmHWM after resetting it);
- the FLOPs of one depth-network pass (``torch.utils.flop_counter.FlopCounterMode``: convolutions
  and matrix products; the bilinear sampling of the cost volume is not counted);
- for the cpu preset, one training step (forward with 1 iteration + backward, train mode) at
  batch 1 and 2.

It prints a table and writes ``benchmarks/results/bench_model.json``.

    OMP_NUM_THREADS=2 python benchmarks/bench_model.py                 # both presets (minutes)
    OMP_NUM_THREADS=2 python benchmarks/bench_model.py --presets cpu --repeats 5
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "bench_model.json"


# --- memory ---------------------------------------------------------------------------------------
def _reset_peak() -> bool:
    """Reset the process's peak RSS (Linux >= 4.0); False where that is not possible."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _peak_mb() -> float:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux reports kB


def _load() -> list[float] | None:
    """1, 5 and 15 minute load averages: other work on a shared machine slows every number."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def measure(fn, repeats: int, warmup: int = 1) -> dict:
    """Median wall time of ``fn()`` and the peak RSS while running it."""
    for _ in range(warmup):
        fn()
    exact = _reset_peak()
    times, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    # CPU seconds (all threads) are steadier than wall time on a shared machine
    return {"median_s": statistics.median(times), "min_s": min(times), "median_cpu_s": statistics.median(cpu),
            "repeats": repeats, "peak_rss_mb": round(_peak_mb(), 1), "peak_is_since_reset": exact}


# --- cases ----------------------------------------------------------------------------------------
def _clip(cfg, batch: int, device):
    g = torch.Generator().manual_seed(0)
    images = (torch.rand(batch, cfg.frames, 3, cfg.height, cfg.width, generator=g) * 255).to(device)
    K = torch.tensor([[0.58 * cfg.width, 1.92 * cfg.height, (cfg.width - 1) / 2, (cfg.height - 1) / 2]])
    poses = torch.eye(4).repeat(batch, cfg.frames, 1, 1)
    poses[:, :, 2, 3] = -0.1 * torch.arange(cfg.frames, dtype=torch.float32)  # 1 m per frame, internal unit
    depth = torch.full((batch, cfg.height, cfg.width), 1.0)  # 10 m, internal unit
    return images, K.repeat(batch, 1).to(device), poses.to(device), depth.to(device)


def depth_flops(model, images, poses, K) -> int:
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with torch.inference_mode(), counter:
        model.depth(images, poses, K)
    return int(counter.get_total_flops())


def _train_step(model, opt, cfg, batch: int, device, sync):
    """One optimiser step on a stand-in loss touching every output (forward, 1 iteration, backward)."""
    images, K, _, depth = _clip(cfg, batch, device)

    def step():
        out = model(images, K, depth_init=depth / cfg.depth_scale)
        loss = sum(d.mean() for d in out.depths) + sum(p[..., :3, 3].abs().mean() for p in out.pose_sets)
        if out.sigmas[-1] is not None:
            loss = loss + out.sigmas[-1].mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sync()

    return step


def bench_preset(name: str, repeats: int, device: torch.device, train_steps: bool) -> dict:
    from deepv2cd.models import DeepV2cD, ModelConfig

    torch.manual_seed(0)
    cfg = ModelConfig.preset(name)
    model = DeepV2cD(cfg).to(device).eval()
    images, K, poses, depth = _clip(cfg, 1, device)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)

    def run(fn):
        def wrapped():
            with torch.inference_mode():
                fn()
            sync()
        return wrapped

    result = {"config": {"height": cfg.height, "width": cfg.width, "frames": cfg.frames,
                         "depth_bins": cfg.depth_bins}, "parameters": model.num_parameters()}
    print(f"[{name}] {cfg.height} x {cfg.width}, N = {cfg.frames}, "
          f"{model.num_parameters()['total'] / 1e6:.2f} M parameters", flush=True)
    result["depth_forward"] = measure(run(lambda: model.depth(images, poses, K)), repeats)
    print(f"  depth network forward   {result['depth_forward']['median_s']:8.3f} s", flush=True)
    result["motion_forward"] = measure(run(lambda: model.motion(images, depth, K)), repeats)
    print(f"  motion network forward  {result['motion_forward']['median_s']:8.3f} s", flush=True)
    # a paper-size predict takes minutes: fewer runs, no warm-up (first-call costs are negligible)
    slow = cfg.height * cfg.width > 100_000
    result["predict_5_iterations"] = measure(
        lambda: (model.predict(images, K, iterations=5), sync()), max(1, repeats // 2) if slow else repeats,
        warmup=0 if slow else 1)
    print(f"  predict, 5 iterations   {result['predict_5_iterations']['median_s']:8.3f} s", flush=True)
    result["depth_forward_flops"] = depth_flops(model, images, poses, K)
    print(f"  depth network FLOPs     {result['depth_forward_flops'] / 1e9:8.1f} G", flush=True)

    if train_steps:
        model.train()
        opt = torch.optim.RMSprop(model.parameters(), lr=1e-4)
        for batch in (1, 2):
            key = f"train_step_batch{batch}"
            result[key] = measure(_train_step(model, opt, cfg, batch, device, sync), repeats, warmup=2)
            print(f"  training step, batch {batch}  {result[key]['median_s']:8.3f} s", flush=True)
        model.eval()
    return result


def _in_subprocess(name: str, args: argparse.Namespace) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "one.json"
        cmd = [sys.executable, __file__, "--presets", name, "--repeats", str(args.repeats), "--device", args.device,
               "--out", str(out)] + (["--threads", str(args.threads)] if args.threads else [])
        subprocess.run(cmd, check=True)
        return json.loads(out.read_text())["presets"][name]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--presets", nargs="+", default=["paper", "cpu"], choices=["paper", "cpu"])
    p.add_argument("--repeats", type=int, default=3, help="timed runs per measurement (median reported)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: OMP_NUM_THREADS)")
    p.add_argument("--out", default=str(DEFAULT_OUT))
    args = p.parse_args(argv)
    if args.repeats < 1:
        print("--repeats: expected >= 1", file=sys.stderr)
        return 2
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)

    report = {
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(),
                    "torch": torch.__version__, "device": str(device),
                    "device_name": torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"},
        "batch": 1,
        "load_average_start": _load(),
        "presets": {},
    }
    for name in args.presets:
        if len(args.presets) == 1:
            report["presets"][name] = bench_preset(name, args.repeats, device, train_steps=name == "cpu")
        else:  # a fresh process per preset, so that each peak memory is that preset's own
            report["presets"][name] = _in_subprocess(name, args)

    report["load_average_end"] = _load()
    from deepv2cd.utils.atomic import atomic_write_text

    print()
    print(f"{'preset':<7} {'depth fwd s':>11} {'motion fwd s':>12} {'predict(5) s':>12} {'peak MB':>8} "
          f"{'depth GFLOP':>11}")
    for name, r in report["presets"].items():
        peak = max(r[k]["peak_rss_mb"] for k in ("depth_forward", "motion_forward", "predict_5_iterations"))
        print(f"{name:<7} {r['depth_forward']['median_s']:>11.3f} {r['motion_forward']['median_s']:>12.3f} "
              f"{r['predict_5_iterations']['median_s']:>12.3f} {peak:>8.0f} {r['depth_forward_flops'] / 1e9:>11.1f}")
    out = Path(args.out)
    atomic_write_text(out, json.dumps(report, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
