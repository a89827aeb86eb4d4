"""``deepv2cd lidar-poses``: camera poses of KITTI raw drives from their velodyne scans."""

from __future__ import annotations

import argparse

NAME = "lidar-poses"
HELP = "camera poses of KITTI raw drives from their velodyne scans (for drives without OXTS)"
DESCRIPTION = """Register the consecutive velodyne scans of a KITTI raw drive (generalized ICP, trimmed so that
moving vehicles do not pull the estimate), chain them, register each scan to the next --hops scans
too and fuse all the motions in a pose graph, and convert them with the day's calibration into
poses of the rectified camera. Writes <drive>_sync/poses_lidar_image_02.txt in KITTI odometry
format (camera-to-world, world = first frame's camera, one line per frame) and a JSON report beside
it: forward/backward agreement, ATE/RPE between the two, and the warp check (lidar points of each
frame looked up in the next with these poses vs identity poses). KITTIRaw reads the file for a
drive without oxts/."""
EXAMPLE = """examples:
  deepv2cd lidar-poses --root kitti_raw/2011_09_26/2011_09_26_drive_0002_sync
  deepv2cd lidar-poses --root kitti_raw --out kitti_poses   # every drive, into kitti_poses/<date>/<drive>_sync/
  deepv2cd eval --checkpoint weights/deepv2cd-driving --data kitti-raw --root kitti_raw \\
      --split-file my_frames.txt --data-option poses_root=kitti_poses"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--root", required=True, help="a drive folder <date>/<drive>_sync, or a KITTI raw root")
    parser.add_argument("--out", help="write under this folder (<date>/<drive>_sync/...) instead of beside the drives")
    parser.add_argument("--camera", type=int, default=2, choices=(2, 3), help="rectified camera (default 2)")
    parser.add_argument("--no-backward", action="store_true", help="skip the backward registration (half the time)")
    parser.add_argument("--no-check", action="store_true", help="skip the warp check on the images")
    parser.add_argument("--voxel", type=float, default=None, help="down-sampling resolution in metres (default 0.25)")
    parser.add_argument("--min-range", type=float, default=None, help="ignore points nearer than this (default 3 m)")
    parser.add_argument("--hops", type=int, default=None,
                        help="register each scan to the next N scans and fuse them in a pose graph "
                             "(default 8; 1: consecutive scans only, 8x fewer registrations)")


def run(args) -> int:
    import dataclasses
    from pathlib import Path

    from ..data.kitti_lidar_poses import find_drives, write_lidar_poses
    from ..data.lidar_odometry import RegistrationConfig

    config = RegistrationConfig()
    if args.voxel is not None:
        if args.voxel <= 0:
            raise ValueError(f"--voxel: expected a positive size in metres, got {args.voxel}")
        config = dataclasses.replace(config, voxel=args.voxel)
    if args.min_range is not None:
        config = dataclasses.replace(config, min_range=args.min_range)
    if args.hops is not None:
        if args.hops < 1:
            raise ValueError(f"--hops: expected a whole number >= 1, got {args.hops}")
        config = dataclasses.replace(config, hops=args.hops)
    for drive in find_drives(args.root):
        out = Path(args.out) / drive.parent.name / drive.name if args.out else None
        write_lidar_poses(drive, camera=args.camera, out_dir=out, config=config, backward=not args.no_backward,
                          check_images=not args.no_check)
    return 0
