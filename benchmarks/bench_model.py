"""Speed, memory and FLOPs of the DeepV2cD networks, in fp32 and bf16, beside this machine's conv rate.

For each preset (``paper`` at 192 x 1088, ``cpu`` at 64 x 192; N = 5 frames, batch 1, random
weights and images), in one process:

- the machine's 3D convolution rate, measured beside the model: four ``Conv3d(32, 32, 3)`` on
  ``[1, 32, 32, 48, 272]`` in fp32 (default layout) and bf16 (channels-last), GFLOP/s;
- ``predict`` with 5 iterations in fp32 and in bf16: median wall seconds over ``--repeats`` runs,
  the peak resident memory of the process (Linux VmHWM after a reset), the effective rate
  ``FIXED_GFLOP / seconds`` and its ratio to the measured bf16 conv rate. ``FIXED_GFLOP`` is the
  work of the model before the fast path (5 iterations, both encoders and both depth heads in every
  iteration, counted with ``FlopCounterMode``): 4318 GFLOP (paper) and 54.5 GFLOP (cpu), so the
  rate compares wall times, not the FLOPs each version happens to do;
- for the cpu preset: a training step (forward with 1 iteration, a stand-in loss on every
  output, backward, RMSProp) at batch 2 in fp32 and bf16, and the forward of a Manydepth-style
  two-frame network at the same size (``benchmarks/manydepth_like.py``: ResNet-18 matching
  encoder with 96 bins, ResNet-18 pose network, Monodepth2 decoder; random weights, fp32 and bf16);
  the two ratios the fast path is judged by (fp32 / bf16 training step; ``predict`` at the default
  precision / Manydepth at its faster one) are also measured side by side, pair after pair
  (:func:`paired_ratio`), which a shared machine's drifting speed cannot bias;
- the FLOPs of one depth-network pass (convolutions and matrix products).

bf16 is measured only where the device runs it natively (AMX or AVX512-BF16 CPUs, CUDA >= sm80):
elsewhere torch emulates it about 30x slower than fp32 and the bf16 rows would take most of an
hour for numbers nobody would use; ``--precisions fp32 bf16`` measures them anyway. Without bf16
the fractions are of the fp32 conv3d rate, and the JSON says which (``conv3d_reference``).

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


def paired_ratio(fn_a, fn_b, repeats: int, warmup: int = 1) -> dict:
    """``time(a) / time(b)`` over ``repeats`` back-to-back pairs, alternating a and b.

    On a shared machine the speed drifts by tens of percent over seconds; two series measured one
    after the other carry that drift into their ratio, pairs measured side by side do not.
    """
    for _ in range(warmup):
        fn_a(), fn_b()
    ratios, ta, tb = [], [], []
    for _ in range(repeats):
        start = time.perf_counter()
        fn_a()
        mid = time.perf_counter()
        fn_b()
        end = time.perf_counter()
        ta.append(mid - start)
        tb.append(end - mid)
        ratios.append((mid - start) / (end - mid))
    return {"median_ratio": round(statistics.median(ratios), 3), "min_ratio": round(min(ratios), 3),
            "max_ratio": round(max(ratios), 3), "median_a_s": statistics.median(ta),
            "median_b_s": statistics.median(tb), "pairs": repeats}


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


def _train_step(model, opt, cfg, batch: int, device, sync, precision: str = "fp32"):
    """One optimiser step on a stand-in loss touching every output (forward, 1 iteration, backward)."""
    images, K, _, depth = _clip(cfg, batch, device)

    def step():
        out = model(images, K, depth_init=depth / cfg.depth_scale, precision=precision)
        loss = sum(d.mean() for d in out.depths) + sum(p[..., :3, 3].abs().mean() for p in out.pose_sets)
        if out.sigmas[-1] is not None:
            loss = loss + out.sigmas[-1].mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sync()

    return step


FIXED_GFLOP = {"paper": 4318.0, "cpu": 54.5}


def conv3d_rates(device: torch.device, repeats: int = 3, precisions: tuple[str, ...] = ("fp32", "bf16")) -> dict:
    """GFLOP/s of four Conv3d(32, 32, 3) on [1, 32, 32, 48, 272]: fp32 default layout, bf16 channels-last."""
    torch.manual_seed(0)
    x = torch.randn(1, 32, 32, 48, 272, device=device)
    flops = 4 * 2 * 27 * 32 * 32 * x[0, 0].numel()
    out = {}
    for precision, name, dtype, fmt in (("fp32", "fp32", torch.float32, torch.contiguous_format),
                                        ("bf16", "bf16_channels_last", torch.bfloat16, torch.channels_last_3d)):
        if precision not in precisions:
            continue
        convs = [torch.nn.Conv3d(32, 32, 3, padding=1).to(device, dtype).to(memory_format=fmt) for _ in range(4)]
        xx = x.to(dtype).contiguous(memory_format=fmt)

        def run(xx=xx, convs=convs):
            with torch.inference_mode():
                y = xx
                for c in convs:
                    y = c(y)
            if device.type == "cuda":
                torch.cuda.synchronize()

        m = measure(run, repeats)
        out[name] = {"gflops": round(flops / m["median_s"] / 1e9, 1), "median_s": m["median_s"]}
    return out


def bench_precisions(device: torch.device, requested: list[str] | None) -> tuple[str, ...]:
    """The precisions to measure: those asked for, else fp32 and bf16 where bf16 is native, fp32 elsewhere."""
    from deepv2cd.models.precision import has_fast_bf16

    if requested:
        return tuple(dict.fromkeys(requested))
    return ("fp32", "bf16") if has_fast_bf16(device) else ("fp32",)


def bench_preset(name: str, repeats: int, device: torch.device, train_steps: bool,
                 precisions: tuple[str, ...] = ("fp32", "bf16")) -> dict:
    from deepv2cd.models import DeepV2cD, ModelConfig

    torch.manual_seed(0)
    cfg = ModelConfig.preset(name)
    model = DeepV2cD(cfg).to(device).eval()
    images, K, poses, depth = _clip(cfg, 1, device)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)

    result = {"config": {"height": cfg.height, "width": cfg.width, "frames": cfg.frames,
                         "depth_bins": cfg.depth_bins}, "parameters": model.num_parameters(),
              "fixed_gflop": FIXED_GFLOP[name], "precisions": list(precisions)}
    print(f"[{name}] {cfg.height} x {cfg.width}, N = {cfg.frames}, "
          f"{model.num_parameters()['total'] / 1e6:.2f} M parameters", flush=True)
    result["conv3d_rate"] = rates = conv3d_rates(device, precisions=precisions)
    reference = "bf16_channels_last" if "bf16_channels_last" in rates else "fp32"
    result["conv3d_reference"] = reference
    print("  conv3d rate            " + "".join(f" {k} {v['gflops']:7.0f}" for k, v in rates.items()) + " GFLOP/s"
          + ("" if "bf16" in precisions else " (bf16 not native here: not measured)"), flush=True)
    # a paper-size predict takes seconds: fewer runs
    slow = cfg.height * cfg.width > 100_000
    runs = max(2, repeats // 2) if slow else repeats
    for precision in precisions:
        # the networks' time: random frames give SIFT nothing to match (five-point poses: docs/predict.md)
        m = measure(lambda precision=precision: (model.predict(images, K, iterations=5, precision=precision,
                                                               pose_source="network"), sync()), runs)
        m["effective_gflops"] = round(FIXED_GFLOP[name] / m["median_s"], 1)
        m["fraction_of_conv3d_rate"] = round(m["effective_gflops"] / rates[reference]["gflops"], 3)
        result[f"predict_5_iterations_{precision}"] = m
        print(f"  predict, 5 iterations, {precision}  {m['median_s']:8.3f} s  {m['effective_gflops']:7.0f} GFLOP/s "
              f"({100 * m['fraction_of_conv3d_rate']:.0f} % of the {reference} conv3d rate), peak "
              f"{m['peak_rss_mb']:.0f} MB", flush=True)
    result["depth_forward_flops"] = depth_flops(model, images, poses, K)
    print(f"  depth network FLOPs     {result['depth_forward_flops'] / 1e9:8.1f} G", flush=True)

    if train_steps:
        model.train()
        opt = torch.optim.RMSprop(model.parameters(), lr=1e-4, foreach=True)
        steps = {precision: _train_step(model, opt, cfg, 2, device, sync, precision) for precision in precisions}
        for precision in precisions:
            key = f"train_step_batch2_{precision}"
            result[key] = measure(steps[precision], repeats, warmup=2)
            print(f"  training step, batch 2, {precision}  {result[key]['median_s']:8.3f} s", flush=True)
        if "bf16" in steps and "fp32" in steps:
            paired = result["train_step_fp32_over_bf16_paired"] = paired_ratio(steps["fp32"], steps["bf16"],
                                                                               2 * repeats)
            print(f"  training step fp32 / bf16, side by side: {paired['median_ratio']:.2f} "
                  f"({paired['min_ratio']:.2f}-{paired['max_ratio']:.2f})", flush=True)
        model.eval()
        md, manydepth_runs = manydepth_like(cfg, device, repeats, precisions)
        result["manydepth_like"] = md
        for precision in precisions:
            ratio = result[f"predict_5_iterations_{precision}"]["median_s"] / md[precision]["median_s"]
            md[precision]["deepv2cd_predict_ratio"] = round(ratio, 2)
            print(f"  Manydepth-style 2-frame forward, {precision}  {md[precision]['median_s']:8.3f} s "
                  f"(DeepV2cD predict / it: {ratio:.2f})", flush=True)
        # the default precision against Manydepth's faster one, side by side
        best = min(precisions, key=lambda p: md[p]["median_s"])
        paired = md["deepv2cd_auto_over_best_paired"] = paired_ratio(
            lambda: (model.predict(images, K, iterations=5, precision="auto", pose_source="network"), sync()),
            manydepth_runs[best], 2 * repeats)
        paired["manydepth_precision"] = best
        print(f"  DeepV2cD predict (auto) / Manydepth-style ({best}), side by side: {paired['median_ratio']:.2f} "
              f"({paired['min_ratio']:.2f}-{paired['max_ratio']:.2f})", flush=True)
    return result


def manydepth_like(cfg, device: torch.device, repeats: int,
                   precisions: tuple[str, ...] = ("fp32", "bf16")) -> tuple[dict, dict]:
    """The forward of benchmarks/manydepth_like.py at the preset's size, fp32 and bf16 autocast.

    Returns:
        The measurements, and the forward of each precision (for side-by-side comparisons).
    """
    import importlib.util

    path = Path(__file__).resolve().parent / "manydepth_like.py"  # a sibling script, not a package
    spec = importlib.util.spec_from_file_location("manydepth_like", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    ManydepthLike = module.ManydepthLike  # noqa: N806 (a class)

    torch.manual_seed(0)
    net = ManydepthLike().to(device).eval()
    key = torch.rand(1, 3, cfg.height, cfg.width, device=device)
    prev = torch.rand(1, 3, cfg.height, cfg.width, device=device)
    K = torch.tensor([[0.58 * cfg.width, 1.92 * cfg.height, (cfg.width - 1) / 2, (cfg.height - 1) / 2]],
                     device=device)
    out, runs = {"parameters": sum(p.numel() for p in net.parameters())}, {}
    for precision in precisions:
        def run(precision=precision):
            with torch.inference_mode(), torch.autocast(device.type, dtype=torch.bfloat16,
                                                        enabled=precision == "bf16"):
                net(key, prev, K)
            if device.type == "cuda":
                torch.cuda.synchronize()

        out[precision] = measure(run, max(repeats, 5))
        runs[precision] = run
    return out, runs


def _in_subprocess(name: str, args: argparse.Namespace) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "one.json"
        cmd = [sys.executable, __file__, "--presets", name, "--repeats", str(args.repeats), "--device", args.device,
               "--out", str(out)] + (["--threads", str(args.threads)] if args.threads else []) \
            + (["--precisions", *args.precisions] if args.precisions else [])
        subprocess.run(cmd, check=True)
        return json.loads(out.read_text())["presets"][name]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--presets", nargs="+", default=["paper", "cpu"], choices=["paper", "cpu"])
    p.add_argument("--repeats", type=int, default=3, help="timed runs per measurement (median reported)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: OMP_NUM_THREADS)")
    p.add_argument("--precisions", nargs="+", choices=["fp32", "bf16"], default=None,
                   help="precisions to measure (default: fp32, and bf16 where the device runs it natively)")
    p.add_argument("--out", default=str(DEFAULT_OUT))
    args = p.parse_args(argv)
    if args.repeats < 1:
        print("--repeats: expected >= 1", file=sys.stderr)
        return 2
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    precisions = bench_precisions(device, args.precisions)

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
            report["presets"][name] = bench_preset(name, args.repeats, device, train_steps=name == "cpu",
                                                   precisions=precisions)
        else:  # a fresh process per preset, so that each peak memory is that preset's own
            report["presets"][name] = _in_subprocess(name, args)

    report["load_average_end"] = _load()
    from deepv2cd.utils.atomic import atomic_write_text

    print()
    print(f"{'preset':<7} {'precision':<9} {'predict(5) s':>12} {'GFLOP/s':>8} {'of conv3d':>9} {'peak MB':>8}")
    for name, r in report["presets"].items():
        for precision in r["precisions"]:
            m = r[f"predict_5_iterations_{precision}"]
            print(f"{name:<7} {precision:<9} {m['median_s']:>12.3f} {m['effective_gflops']:>8.0f} "
                  f"{100 * m['fraction_of_conv3d_rate']:>8.0f}% {m['peak_rss_mb']:>8.0f}")
    out = Path(args.out)
    atomic_write_text(out, json.dumps(report, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
