"""How the frames are shrunk to the model's size matters: plain bilinear sampling or averaging.

SynthRoom clips are rendered at ``--scale`` times the indoor model's size (as real 640 x 480 frames
are several times its 128 x 96), shrunk to it either by plain bilinear sampling (``resize_bilinear``,
cv2's convention, what the KITTI loaders do as DeepV2D did) or by the averaging bilinear resize
(``resize_antialiased``, Pillow's, what ``TUMRGBD`` and ``ImageFolder`` do), and predicted; the depth
(median scaling, 0.2-10 m, ground truth at the model's size by nearest sampling) and the poses of
the keyframe-to-neighbour pairs are scored.

    python benchmarks/resize_filter.py [--checkpoint weights/deepv2cd-indoor] [--split test]
        [--clips 32] [--frames 3] [--scale 4]
"""

from __future__ import annotations

import argparse
import sys

import torch
import torch.nn.functional as F


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default="weights/deepv2cd-indoor")
    p.add_argument("--split", default="test", choices=("train", "val", "test"))
    p.add_argument("--clips", type=int, default=32)
    p.add_argument("--frames", type=int, default=3)
    p.add_argument("--scale", type=int, default=4)
    args = p.parse_args(argv)
    from deepv2cd.commands.predict import resolve_checkpoint
    from deepv2cd.data.raster import resize_antialiased, resize_bilinear
    from deepv2cd.data.registry import DataRequest, build_dataset
    from deepv2cd.eval.metrics import depth_metrics
    from deepv2cd.eval.poses import pose_errors, summarize_pose_errors
    from deepv2cd.geometry import resize_intrinsics
    from deepv2cd.models import DeepV2cD

    model = DeepV2cD.from_pretrained(resolve_checkpoint(args.checkpoint)).eval()
    cfg = model.config
    net = (cfg.height, cfg.width)
    big = (cfg.height * args.scale, cfg.width * args.scale)
    data = build_dataset(DataRequest(name="synthroom", split=args.split, frames=args.frames, size=big,
                                     limit=args.clips))
    filters = {"plain bilinear": resize_bilinear, "averaging": resize_antialiased}
    scores = {name: ([], []) for name in filters}
    with torch.inference_mode():
        for i in range(len(data)):
            clip = data[i]
            K = resize_intrinsics(clip.intrinsics[None], big, net)
            gt = F.interpolate(clip.depth[None, None], size=net, mode="nearest")[0, 0]
            for name, resize in filters.items():
                pred = model.predict(resize(clip.images, net)[None], K, precision="fp32", pose_source="network")
                scores[name][0].append(depth_metrics(pred.depth[0], gt, min_depth=0.2, max_depth=10.0)["abs_rel"])
                scores[name][1].append(pose_errors(pred.poses, clip.poses[None]))
    print(f"{args.checkpoint}: SynthRoom {args.split}, {len(data)} clips of {args.frames} frames rendered at "
          f"{big[0]}x{big[1]}, shrunk to {net[0]}x{net[1]}")
    for name, (abs_rel, errors) in scores.items():
        s = summarize_pose_errors(errors)
        print(f"  {name:<15} abs rel {sum(abs_rel) / len(abs_rel):.4f}  rotation {s['rot_deg']:.3f} °  "
              f"translation direction {s['trans_dir_deg']:.1f} °")
    return 0


if __name__ == "__main__":
    sys.exit(main())
