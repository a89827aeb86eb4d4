"""Where a checkpoint's poses come from on the real clips: the pose network or the Flow-SE3 updates.

For every clip in ``../shared/data/real/`` it runs the model, then, with the predicted keyframe depth
fixed, one motion-network call and prints the photometric error (as ``benchmarks/real_clips.py``,
grey levels 0-255, over the pixels valid under each warp) of

- identity poses;
- the pose-initialisation network's poses and those after each Flow-SE3 update;
- the same updates started from identity poses instead;
- poses fitted directly to the photometric error by gradient descent from identity, with the same
  depth (a reference: how well some poses explain the clip given this depth).

If the updates leave the pose network's poses nearly unchanged, the poses on out-of-domain video are
whatever the pose network's prior says; if the fitted poses do much better, the depth is not what
limits them.

    python benchmarks/pose_diagnosis.py [--checkpoint weights/deepv2cd-driving] [--clips scannet_0 ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "real"


def fitted_poses(images, depth, intrinsics, steps: int = 300, lr: float = 3e-3) -> torch.Tensor:
    """Keyframe-relative poses minimising the mean L1 of the warped neighbours (Adam on se3)."""
    from deepv2cd.geometry import se3_exp, warp

    n = images.shape[0]
    xi = torch.zeros(n - 1, 6, requires_grad=True)
    opt = torch.optim.Adam([xi], lr=lr)
    K = intrinsics.reshape(1, 4).expand(n - 1, 4)
    Z = depth[None].expand(n - 1, *depth.shape)
    for _ in range(steps):
        warped, valid = warp(images[1:], Z, se3_exp(xi), K)
        err = ((warped - images[:1]).abs().mean(1) * valid).sum() / valid.sum().clamp_min(1)
        opt.zero_grad()
        err.backward()
        opt.step()
    return torch.cat([torch.eye(4)[None], se3_exp(xi.detach())])


def diagnose(model, folder_path: Path) -> dict:
    from deepv2cd.data import ImageFolder
    from deepv2cd.predict import photometric_error

    folder = ImageFolder(folder_path, size=(model.config.height, model.config.width))
    images = torch.as_tensor(folder.images()).float()
    if images.shape[-1] == 3:  # [n, H, W, 3] -> [n, 3, H, W]
        images = images.permute(0, 3, 1, 2)
    K = torch.as_tensor(folder.intrinsics).float()
    pred = model.predict(folder.images(), folder.intrinsics, keyframe=0, pose_source="network")
    depth = pred.depth[0].float()

    def error(poses_m):
        return photometric_error(images, depth, poses_m, K, keyframe=0)["predicted"]

    n = images.shape[0]
    row = {"identity": error(torch.eye(4).repeat(n, 1, 1)), "predicted": error(pred.poses[0])}
    with torch.no_grad():
        for start, init in (("pose network", None), ("identity", torch.eye(4).repeat(1, n, 1, 1))):
            out = model.motion_only(images[None], depth[None], init, K[None])
            row[f"from {start}"] = [error(out.poses_in_metres(p)[0]) for p in out.motion[0].poses]
    row["fitted"] = error(fitted_poses(images, depth, K))
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=str(ROOT / "weights" / "deepv2cd-driving"))
    p.add_argument("--data", default=str(DEFAULT_DATA), help="folder of the real clips")
    p.add_argument("--clips", nargs="*", default=None, help="clip names (default: all)")
    args = p.parse_args(argv)
    data = Path(args.data)
    if not data.is_dir():
        print(f"real clips not found at {data}", file=sys.stderr)
        return 2
    from deepv2cd.commands.predict import resolve_checkpoint
    from deepv2cd.models import DeepV2cD

    try:
        model = DeepV2cD.from_pretrained(resolve_checkpoint(args.checkpoint)).eval()
    except (FileNotFoundError, ValueError) as exc:
        print(exc, file=sys.stderr)
        return 2
    clips = sorted(c for c in data.iterdir() if c.is_dir() and (args.clips is None or c.name in args.clips))
    print(f"{'clip':<10} {'identity':>8} {'predicted':>9}  {'pose net, then each update':<27} "
          f"{'identity, then each update':<27} {'fitted':>6}")
    for clip in clips:
        r = diagnose(model, clip)
        seq = lambda xs: " ".join(f"{x:5.1f}" for x in xs)  # noqa: E731
        print(f"{clip.name:<10} {r['identity']:>8.2f} {r['predicted']:>9.2f}  {seq(r['from pose network']):<27} "
              f"{seq(r['from identity']):<27} {r['fitted']:>6.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
