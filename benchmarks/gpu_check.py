"""One command for the first CUDA machine at hand: CUDA tests, then timings and peak memory.

    python benchmarks/gpu_check.py --out gpu_check.json        # (on the GPU machine)

It runs ``tests/models/test_cuda.py``, then for the ``paper`` and ``cpu`` presets (random weights,
N = 5, batch 1): ``predict`` with 5 iterations in fp32 and bf16 and a training step (forward with
1 iteration, a stand-in loss on every output, backward, RMSProp) in fp32 and bf16 at batch 2
(the paper preset at its training batch of 3 too), with the peak GPU memory of each. Everything goes
into one JSON file; the exit status is the test run's.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]


def timed(fn, repeats: int) -> dict:
    fn()
    torch.cuda.synchronize()
    torch.cuda.reset_peak_memory_stats()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        torch.cuda.synchronize()
        times.append(time.perf_counter() - start)
    times.sort()
    return {"median_s": times[len(times) // 2], "min_s": times[0], "repeats": repeats,
            "peak_gpu_mb": round(torch.cuda.max_memory_allocated() / 2**20, 1)}


def preset_timings(name: str, repeats: int) -> dict:
    from deepv2cd.models import DeepV2cD, ModelConfig

    torch.manual_seed(0)
    cfg = ModelConfig.preset(name)
    model = DeepV2cD(cfg).cuda().eval()
    g = torch.Generator().manual_seed(0)
    out = {"parameters": model.num_parameters()}

    def clip(batch):
        images = (torch.rand(batch, cfg.frames, 3, cfg.height, cfg.width, generator=g) * 255).cuda()
        K = torch.tensor([[0.58 * cfg.width, 1.92 * cfg.height, (cfg.width - 1) / 2, (cfg.height - 1) / 2]])
        return images, K.repeat(batch, 1).cuda()

    images, K = clip(1)
    for precision in ("fp32", "bf16"):
        out[f"predict_5_iterations_{precision}"] = timed(
            lambda p=precision: model.predict(images, K, iterations=5, precision=p, pose_source="network"), repeats)
        print(f"[{name}] predict {precision}: {out[f'predict_5_iterations_{precision}']}", flush=True)
    model.train()
    opt = torch.optim.RMSprop(model.parameters(), lr=1e-4)
    for batch in (2, 3) if name == "paper" else (2,):
        images, K = clip(batch)
        depth = torch.full((batch, cfg.height, cfg.width), 10.0, device="cuda")
        for precision in ("fp32", "bf16"):
            def step(p=precision, images=images, K=K, depth=depth):
                res = model(images, K, depth_init=depth, precision=p)
                loss = sum(d.mean() for d in res.depths) + sum(q[..., :3, 3].abs().mean() for q in res.pose_sets)
                if res.sigmas[-1] is not None:
                    loss = loss + res.sigmas[-1].mean()
                opt.zero_grad()
                loss.backward()
                opt.step()

            key = f"train_step_batch{batch}_{precision}"
            out[key] = timed(step, repeats)
            print(f"[{name}] {key}: {out[key]}", flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="gpu_check.json", help="JSON file to write (default: gpu_check.json)")
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    if not torch.cuda.is_available():
        print("gpu_check: no CUDA device here; run it on a machine with one", file=sys.stderr)
        return 2
    tests = subprocess.run([sys.executable, "-m", "pytest", "-q", str(ROOT / "tests/models/test_cuda.py")], cwd=ROOT)
    report = {"device": torch.cuda.get_device_name(), "capability": list(torch.cuda.get_device_capability()),
              "torch": torch.__version__, "cuda": torch.version.cuda, "platform": platform.platform(),
              "tests_exit_status": tests.returncode, "presets": {}}
    for name in ("cpu", "paper"):
        report["presets"][name] = preset_timings(name, args.repeats)
    Path(args.out).write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {args.out}")
    return tests.returncode


if __name__ == "__main__":
    sys.exit(main())
