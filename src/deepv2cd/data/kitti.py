"""KITTI raw (Eigen split): clips of the left colour camera, poses from OXTS or lidar, lidar or annotated depth.

The root is the KITTI raw download as it unpacks::

    ROOT/2011_09_26/calib_cam_to_cam.txt  calib_velo_to_cam.txt  calib_imu_to_velo.txt
    ROOT/2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000069.png
                                              /velodyne_points/data/0000000069.bin
                                              /oxts/data/0000000069.txt
                                              /proj_depth/groundtruth/image_02/0000000069.png   (improved GT)

The improved ground truth (KITTI's ``data_depth_annotated``) may also stay as it unpacks, in
``ROOT/train/<drive>_sync/proj_depth/...`` or ``ROOT/val/...`` (or the same under ``depth_root``).

Preprocessing is DeepV2D's: every image is resized to 1088 x 300 and its top 108 rows are cropped
(192 x 1088), the intrinsics follow; a clip is the window of N frames centred on the keyframe,
clamped at the ends of the drive, keyframe first. Poses are world-to-camera of the rectified camera
(``T_cam_imu inv(T_w_imu)``), with the world frame put at the keyframe camera (keyframe pose =
identity). A drive without ``oxts/`` takes its poses from the file ``deepv2cd lidar-poses`` writes
(``<drive>_sync/poses_lidar_image_02.txt``, KITTI odometry format, one line per frame), in the
drive folder or under ``poses_root`` in the same ``<date>/<drive>_sync/`` layout. ``depth`` is the
training supervision at model size; ``meta["eval_depth"]`` keeps the
evaluation ground truth at native resolution as the published protocols make it.
"""

from __future__ import annotations

import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from ..io.poses import read_poses_kitti
from .clip import Clip
from .kitti_calib import KittiCalibration, load_kitti_calibration
from .kitti_lidar_poses import lidar_pose_file
from .kitti_oxts import drive_scale, imu_pose, read_oxts
from .kitti_velodyne import read_velodyne, velodyne_depth, velodyne_depth_protocol
from .raster import read_png_scaled, read_rgb
from .splits import KittiFrame, KittiSplit, clamp_window, parse_kitti_split
from .view import ModelView

GT_KINDS = ("velodyne", "improved")
POSE_SOURCES = ("auto", "oxts", "lidar")

# Split files looked for in the root when none is given, in this order (the names they are
# published under by Monodepth2 and DeepV2D).
DEFAULT_SPLIT_FILES = {
    ("test", "velodyne"): ("eigen_test_files.txt", "test_files_eigen.txt", "deepv2d_test_files_eigen.txt",
                           "splits/eigen/test_files.txt"),
    ("test", "improved"): ("eigen_benchmark_test_files.txt", "splits/eigen_benchmark/test_files.txt"),
    ("train", "velodyne"): ("train_scenes_eigen.txt", "deepv2d_train_scenes_eigen.txt",
                            "splits/train_scenes_eigen.txt"),
}
DEFAULT_SPLIT_FILES[("train", "improved")] = DEFAULT_SPLIT_FILES[("train", "velodyne")]

_DATE = re.compile(r"^\d{4}_\d{2}_\d{2}$")


def _frame_numbers(folder: Path, suffix: str) -> frozenset[int]:
    """Frame indices of the ``%010d<suffix>`` files in ``folder`` (empty when it does not exist)."""
    try:
        names = os.listdir(folder)
    except FileNotFoundError:
        return frozenset()
    return frozenset(int(n[: -len(suffix)]) for n in names if n.endswith(suffix) and n[: -len(suffix)].isdigit())


@dataclass(frozen=True)
class _Drive:
    """What exists on disk for one drive and camera."""

    date: str
    drive: str
    camera: int
    path: Path
    length: int
    images: frozenset[int]
    velodyne: frozenset[int]
    improved_dir: Path
    improved: frozenset[int]
    pose_file: Path | None = None  # lidar poses (None: OXTS)

    def image(self, k: int) -> Path:
        return self.path / f"image_0{self.camera}" / "data" / f"{k:010d}.png"

    def velo(self, k: int) -> Path:
        return self.path / "velodyne_points" / "data" / f"{k:010d}.bin"

    def oxts(self, k: int) -> Path:
        return self.path / "oxts" / "data" / f"{k:010d}.txt"

    def improved_gt(self, k: int) -> Path:
        return self.improved_dir / f"{k:010d}.png"


@dataclass(frozen=True)
class _Sample:
    drive: tuple[str, int]
    keyframe: int
    window: tuple[int, ...]


def check_kitti_root(root: str | os.PathLike) -> Path:
    """Return ``root`` as a Path after checking it looks like a KITTI raw root.

    Raises:
        FileNotFoundError: the folder does not exist.
        ValueError: no ``<date>/calib_cam_to_cam.txt`` and no ``<date>/<date>_drive_NNNN_sync`` inside.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: KITTI raw root folder not found")
    for child in root.iterdir():
        if child.is_dir() and _DATE.match(child.name):
            if (child / "calib_cam_to_cam.txt").is_file() or any(child.glob(f"{child.name}_drive_*_sync")):
                return root
    raise ValueError(f"{root}: not a KITTI raw root (expected <date>/calib_cam_to_cam.txt and "
                     "<date>/<date>_drive_NNNN_sync/ folders, e.g. 2011_09_26/2011_09_26_drive_0002_sync)")


def find_split_file(root: Path, split: str, gt: str) -> Path:
    """The default split file for ``(split, gt)`` found in ``root``, or a ValueError naming the candidates."""
    names = DEFAULT_SPLIT_FILES[(split, gt)]
    for name in names:
        if (root / name).is_file():
            return root / name
    raise ValueError(f"--split-file: KITTI raw {split} needs a split file; pass one or put one of "
                     f"{', '.join(names)} in {root}")


class KITTIRaw(Dataset):
    """KITTI raw clips on the Eigen split: training scenes (all their frames) or the test frames.

    Args:
        root: KITTI raw root (see the module docstring for the layout).
        split: ``"test"`` or ``"train"`` (there is no published validation split); selects the default
            split file when ``split_file`` is None.
        split_file: a split file in the Monodepth2 or DeepV2D format: frames
            (``eigen_test_files.txt``: 697, ``eigen_benchmark_test_files.txt``: 652) or scenes
            (``train_scenes_eigen.txt``: every frame of those drives).
        frames: clip length N (5 in the paper).
        gt: ``"velodyne"`` (projected raw lidar) or ``"improved"`` (KITTI's annotated depth maps).
        size: model input ``(H, W)``; the default is DeepV2D's 192 x 1088, another size resizes that.
        depth_root: where the annotated depth maps are, when not inside ``root``.
        poses: ``"oxts"``, ``"lidar"`` (the ``deepv2cd lidar-poses`` file) or ``"auto"`` (OXTS when the
            drive has it, else the lidar pose file).
        poses_root: where the lidar pose files are, in the ``<date>/<drive>_sync/`` layout, when not
            in the drive folders themselves.
        clamp_to_split: clamp each clip's window to the run of consecutive split frames around its
            keyframe instead of to the drive, so that clips of a training range and of a validation
            range of one drive never share a frame.
        alignment_scale: also give each clip, in ``meta["alignment_images"]``, its frames in the same
            view at up to this many times ``size`` (never above the native crop; the averaging
            resize), for ``predict(..., alignment_images=)``: ``deepv2cd eval`` aligns the poses on
            them where the refinement is on, while the networks see the frames they were trained on.

    A frame listed in the split whose files are missing is skipped; the count is printed (as the
    published evaluation scripts do) and kept in :attr:`skipped`.

    Each item is a :class:`~deepv2cd.data.Clip` whose ``meta`` holds ``dataset``, ``sequence``,
    ``frame``, ``frames``, ``gt``, ``eval_depth`` (``[h0, w0]`` metres at native resolution, 0 = none),
    ``eval_box`` (:meth:`ModelView.eval_box`) and ``eval_crop`` (``"garg"``).

    Example:
        >>> data = KITTIRaw("/data/kitti_raw", split_file="eigen_test_files.txt")   # doctest: +SKIP
        >>> clip = data[0]; clip.images.shape, clip.meta["eval_depth"].shape       # doctest: +SKIP
        (torch.Size([5, 3, 192, 1088]), torch.Size([375, 1242]))
    """

    def __init__(self, root: str | os.PathLike, split: str = "test", split_file: str | os.PathLike | None = None,
                 frames: int = 5, gt: str = "velodyne", size: tuple[int, int] = (192, 1088),
                 depth_root: str | os.PathLike | None = None, poses: str = "auto",
                 poses_root: str | os.PathLike | None = None, clamp_to_split: bool = False,
                 alignment_scale: float | None = None) -> None:
        if split not in ("train", "test") and not (split == "val" and split_file is not None):
            # No validation split is published for the Eigen protocol; a trainer asking for one gets this error.
            raise ValueError(f"split: KITTI raw has 'train' (Eigen train scenes) and 'test' (Eigen test frames), "
                             f"got {split!r} (a validation split needs its own split file)")
        if poses not in POSE_SOURCES:
            raise ValueError(f"poses: expected one of {POSE_SOURCES}, got {poses!r}")
        if gt not in GT_KINDS:
            raise ValueError(f"gt: expected one of {GT_KINDS}, got {gt!r}")
        if frames < 1:
            raise ValueError(f"frames: expected at least 1, got {frames}")
        if len(size) != 2 or min(size) <= 0:
            raise ValueError(f"size: expected a positive (height, width), got {size}")
        if alignment_scale is not None and (isinstance(alignment_scale, bool) or not alignment_scale >= 1):
            raise ValueError(f"alignment_scale: expected a number >= 1, got {alignment_scale!r}")
        self.alignment_scale = None if alignment_scale is None else float(alignment_scale)
        self.root = check_kitti_root(root)
        self.split = split
        self.frames = int(frames)
        self.gt = gt
        self.size = (int(size[0]), int(size[1]))
        self.depth_root = Path(depth_root) if depth_root is not None else None
        self.poses = poses
        self.poses_root = Path(poses_root) if poses_root is not None else None
        self.clamp_to_split = bool(clamp_to_split)
        self.split_file = Path(split_file) if split_file is not None else find_split_file(self.root, split, gt)
        self.split_entries: KittiSplit = parse_kitti_split(self.split_file)

        self._drives: dict[tuple[str, int], _Drive | None] = {}
        self._calib: dict[tuple[str, int], KittiCalibration] = {}
        self._scale: dict[tuple[str, int], float] = {}
        self._lidar_poses: dict[tuple[str, int], np.ndarray] = {}
        self._listed: dict[tuple[str, int], set[int]] = {}
        self.samples: list[_Sample] = []
        self.skipped: list[str] = []
        self.no_ground_truth = 0
        self._index()
        self._report()

    # -- index ---------------------------------------------------------------------------------------

    def _drive(self, date: str, drive: str, camera: int) -> _Drive | None:
        key = (drive, camera)
        if key not in self._drives:
            path = self.root / date / f"{drive}_sync"
            if not path.is_dir():
                self._drives[key] = None
                return None
            # Where the annotated maps are; when absent, where they would be (named in skip messages).
            improved_dir = self._improved_dir(date, drive, camera) or \
                path / "proj_depth" / "groundtruth" / f"image_0{camera}"
            if (date, camera) not in self._calib:
                # A missing or incomplete calibration is an error, not a skipped frame.
                self._calib[(date, camera)] = load_kitti_calibration(self.root / date, camera)
            oxts = len(_frame_numbers(path / "oxts" / "data", ".txt"))
            images = _frame_numbers(path / f"image_0{camera}" / "data", ".png")
            pose_file = self._pose_file(date, drive, camera, path, oxts)
            self._drives[key] = _Drive(
                date=date, drive=drive, camera=camera, path=path,
                length=oxts if pose_file is None else len(self._read_lidar_poses(key, pose_file, images)),
                images=images,
                velodyne=_frame_numbers(path / "velodyne_points" / "data", ".bin"),
                improved_dir=improved_dir,
                improved=_frame_numbers(improved_dir, ".png"),
                pose_file=pose_file,
            )
        return self._drives[key]

    def _pose_file(self, date: str, drive: str, camera: int, path: Path, oxts: int) -> Path | None:
        """The lidar pose file of a drive, None when its poses come from OXTS; a clear error when it has neither."""
        if self.poses == "oxts" or (self.poses == "auto" and oxts):
            if not oxts:
                raise ValueError(f"{path}: no OXTS files in oxts/data (poses='oxts')")
            return None
        candidates = [lidar_pose_file(path, camera)]
        if self.poses_root is not None:
            candidates.insert(0, lidar_pose_file(self.poses_root / date / f"{drive}_sync", camera))
        for candidate in candidates:
            if candidate.is_file():
                return candidate
        raise ValueError(f"{path}: no poses: neither oxts/data nor {candidates[0].name} (looked in "
                         f"{', '.join(str(c.parent) for c in candidates)}); make them with "
                         f"'deepv2cd lidar-poses --root {path}'")

    def _read_lidar_poses(self, key: tuple[str, int], pose_file: Path, images: frozenset[int]) -> np.ndarray:
        poses = read_poses_kitti(pose_file).numpy()
        if images and len(poses) != max(images) + 1:
            raise ValueError(f"{pose_file}: {len(poses)} poses, but the drive has frames 0 to {max(images)} "
                             f"({max(images) + 1} expected, one line per frame)")
        self._lidar_poses[key] = poses
        return poses

    def _improved_dir(self, date: str, drive: str, camera: int) -> Path | None:
        tail = Path(f"{drive}_sync") / "proj_depth" / "groundtruth" / f"image_0{camera}"
        bases = [self.root / date, self.root / "train", self.root / "val", self.root]
        if self.depth_root is not None:
            bases = [self.depth_root / "train", self.depth_root / "val", self.depth_root / date, self.depth_root,
                     *bases]
        for base in bases:
            if (base / tail).is_dir():
                return base / tail
        return None

    def _requests(self) -> list[KittiFrame]:
        if self.split_entries.frames:
            return list(self.split_entries.frames)
        requests = []
        for scene in self.split_entries.scenes:
            date = scene[:10]
            drive = self._drive(date, scene, 2)
            if drive is None:
                self.skipped.append(f"{self.root / date / (scene + '_sync')} (whole drive)")
                continue
            requests += [KittiFrame(date, scene, k, 2) for k in range(drive.length)]
        return requests

    def _index(self) -> None:
        for req in self._requests():
            drive = self._drive(req.date, req.drive, req.camera)
            if drive is None:
                self.skipped.append(str(self.root / req.drive_dir))
                continue
            if not 0 <= req.frame < drive.length:
                self.skipped.append(str(drive.oxts(req.frame) if drive.pose_file is None else drive.image(req.frame)))
                continue
            window = self._window(req, drive)
            missing = [k for k in window if k not in drive.images]
            if missing:
                self.skipped.append(str(drive.image(missing[0])))
                continue
            has_gt = req.frame in (drive.velodyne if self.gt == "velodyne" else drive.improved)
            if not has_gt:
                if self.split_entries.frames:
                    path = drive.velo(req.frame) if self.gt == "velodyne" else drive.improved_gt(req.frame)
                    self.skipped.append(str(path))
                else:
                    # Annotated maps leave out the first and last frames of every drive: not an error.
                    self.no_ground_truth += 1
                continue
            self.samples.append(_Sample((req.drive, req.camera), req.frame, tuple(window)))

    def _window(self, req: KittiFrame, drive: _Drive) -> list[int]:
        if not self.clamp_to_split:
            return clamp_window(req.frame, self.frames, drive.length)
        if not self._listed:
            for f in self.split_entries.frames:
                self._listed.setdefault((f.drive, f.camera), set()).add(f.frame)
        listed = self._listed.get((req.drive, req.camera))
        if listed is None:  # a scene list names every frame of its drives: the drive is the run
            return clamp_window(req.frame, self.frames, drive.length)
        first = last = req.frame
        while first - 1 in listed:
            first -= 1
        while last + 1 in listed:
            last += 1
        return [first + k for k in clamp_window(req.frame - first, self.frames, last - first + 1)]

    def _report(self) -> None:
        listed = len(self.split_entries)
        if self.skipped:
            print(f"KITTIRaw: skipped {len(self.skipped)} of {listed} entries of {self.split_file} that are missing "
                  f"under {self.root} (first: {self.skipped[0]})", file=sys.stderr)
        if self.no_ground_truth:
            print(f"KITTIRaw: {self.no_ground_truth} frames have no {self.gt} ground truth and are left out",
                  file=sys.stderr)
        if not self.samples:
            raise ValueError(f"{self.split_file}: none of its {listed} entries was found under {self.root}")

    # -- items ---------------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.samples)

    def calibration(self, index: int) -> KittiCalibration:
        """The calibration used by clip ``index``."""
        drive = self._drives[self.samples[index].drive]
        return self._calib[(drive.date, drive.camera)]

    def _poses(self, drive: _Drive, window: tuple[int, ...], calib: KittiCalibration) -> torch.Tensor:
        key = (drive.drive, drive.camera)
        if drive.pose_file is not None:
            # world-to-camera poses of this camera already; the world is moved to the keyframe
            g = self._lidar_poses[key][list(window)]
            return torch.from_numpy(g @ np.linalg.inv(g[0])).float()
        if key not in self._scale:
            self._scale[key] = drive_scale(drive.path / "oxts" / "data")
        scale = self._scale[key]
        T_cam_imu = calib.T_cam_imu
        # World-to-camera g_k = T_cam_imu inv(T_w_imu(k)); the world is then moved to the keyframe camera
        # (g_k inv(g_0)) so that translations are small numbers, in float64 until the end.
        g = [T_cam_imu @ np.linalg.inv(imu_pose(read_oxts(drive.oxts(k)), scale)) for k in window]
        g0_inv = np.linalg.inv(g[0])
        return torch.from_numpy(np.stack([gk @ g0_inv for gk in g])).float()

    def __getitem__(self, index: int) -> Clip:
        sample = self.samples[index]
        drive = self._drives[sample.drive]
        calib = self._calib[(drive.date, drive.camera)]
        frames = [read_rgb(drive.image(k)) for k in sample.window]
        native = tuple(frames[0].shape[-2:])
        for k, image in zip(sample.window, frames):
            if tuple(image.shape[-2:]) != native:
                raise ValueError(f"{drive.image(k)}: size {tuple(image.shape[-2:])} differs from the keyframe's "
                                 f"{native}")
        view = ModelView.kitti(native, self.size)
        stacked = torch.stack(frames)
        images = view.image(stacked)
        intrinsics = view.intrinsics(torch.from_numpy(calib.intrinsics)).float()

        if self.gt == "velodyne":
            points = read_velodyne(drive.velo(sample.keyframe))
            depth = torch.from_numpy(velodyne_depth(points, calib.T_cam_velo, intrinsics.double().numpy(), self.size))
            eval_depth = torch.from_numpy(velodyne_depth_protocol(points, calib, native))
        else:
            eval_depth = torch.from_numpy(read_png_scaled(drive.improved_gt(sample.keyframe)))
            if tuple(eval_depth.shape) != native:
                raise ValueError(f"{drive.improved_gt(sample.keyframe)}: size {tuple(eval_depth.shape)} differs "
                                 f"from the image's {native}")
            depth = view.nearest(eval_depth)

        meta = {
            "dataset": "kitti-raw",
            "sequence": drive.drive,
            "date": drive.date,
            "camera": drive.camera,
            "frame": sample.keyframe,
            "frames": list(sample.window),
            "gt": self.gt,
            "native_size": native,
            "eval_depth": eval_depth,
            "eval_box": view.eval_box(),
            "eval_crop": "garg",
            "poses_valid": True,
        }
        if self.alignment_scale is not None:  # as predict sizes its alignment, from the crop's size
            from ..models.refinement import refinement_size

            big = refinement_size(tuple(view.box[2:]), self.size, self.alignment_scale)
            meta["alignment_images"] = view.image_at(stacked, big)
        return Clip(images=images, intrinsics=intrinsics, poses=self._poses(drive, sample.window, calib),
                    depth=depth, meta=meta)
