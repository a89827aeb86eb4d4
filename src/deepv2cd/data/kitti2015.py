"""KITTI 2015 scene flow, training split: 200 keyframes with dense depth and moving-object masks.

The root holds the ``training`` folder as KITTI's scene flow downloads unpack into it
(``data_scene_flow``, ``data_scene_flow_multiview``, ``data_scene_flow_calib``)::

    ROOT/training/image_2/000000_10.png              keyframe (frame 10 of its 21-frame sequence)
    ROOT/training/image_2/000000_08.png ...          multiview neighbours 00..20
    ROOT/training/disp_occ_0/000000_10.png           uint16 disparity * 256, 0 = none
    ROOT/training/obj_map/000000_10.png              moving objects: id > 0
    ROOT/training/calib_cam_to_cam/000000.txt        per-frame calibration (P_rect_02)

The images get DeepV2D's KITTI preprocessing (1088 x 300, top 108 rows cropped). Depth is
``fx * 0.54 / disparity`` (the published protocol's baseline, with ``fx`` of ``P_rect_02``). The
evaluation ground truth (``meta["eval_depth"]``) and the dynamic mask (``meta["eval_dynamic"]``)
stay at native resolution; ``clip.depth`` and ``clip.dynamic`` are their nearest-neighbour versions
at model size. The data set has no poses: ``clip.poses`` are identities and
``meta["poses_valid"]`` is False.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from .clip import Clip
from .kitti_calib import intrinsics_from_projection, read_calib_file
from .raster import read_png_labels, read_png_scaled, read_rgb
from .splits import clamp_window
from .view import ModelView

BASELINE = 0.54  # metres, the value the published KITTI 2015 depth protocol uses
KEYFRAME = 10  # the annotated frame of each 21-frame sequence
SEQUENCE_LENGTH = 21

_KEY = re.compile(r"^(\d{6})_10\.png$")


class KITTI2015(Dataset):
    """KITTI 2015 scene flow training frames as clips with dense depth and a moving-object mask.

    Args:
        root: the folder holding ``training/`` (see the module docstring).
        frames: clip length N; the window is centred on frame 10 (5 frames: 10, 8, 9, 11, 12).
        size: model input ``(H, W)``.
        split: ``"test"``: the 200 annotated frames, the paper's KITTI 2015 evaluation.

    Frames whose files are missing (e.g. the multiview neighbours) are skipped with a printed count.

    Example:
        >>> data = KITTI2015("/data/kitti2015")                          # doctest: +SKIP
        >>> clip = data[0]; clip.dynamic.shape, clip.meta["eval_dynamic"].shape   # doctest: +SKIP
        (torch.Size([192, 1088]), torch.Size([375, 1242]))
    """

    def __init__(self, root: str | os.PathLike, frames: int = 5, size: tuple[int, int] = (192, 1088),
                 split: str = "test") -> None:
        if split != "test":
            raise ValueError(f"split: KITTI 2015 has its 200 annotated frames as the 'test' split, got {split!r}")
        if frames < 1:
            raise ValueError(f"frames: expected at least 1, got {frames}")
        if len(size) != 2 or min(size) <= 0:
            raise ValueError(f"size: expected a positive (height, width), got {size}")
        self.root = Path(root)
        self.frames = int(frames)
        self.size = (int(size[0]), int(size[1]))
        self.training = self.root / "training"
        if not self.root.is_dir():
            raise FileNotFoundError(f"{self.root}: KITTI 2015 root folder not found")
        if not (self.training / "image_2").is_dir() or not (self.training / "disp_occ_0").is_dir():
            raise ValueError(f"{self.root}: not a KITTI 2015 root (expected training/image_2/ and "
                             "training/disp_occ_0/ from data_scene_flow)")
        keys = sorted(int(m[1]) for n in os.listdir(self.training / "disp_occ_0") if (m := _KEY.match(n)))
        self.samples: list[tuple[int, tuple[int, ...]]] = []
        self.skipped: list[str] = []
        window = tuple(clamp_window(KEYFRAME, self.frames, SEQUENCE_LENGTH))
        for key in keys:
            needed = [self._image(key, k) for k in window]
            needed += [self._path("obj_map", f"{key:06d}_10.png"), self._calib_path(key)]
            missing = [p for p in needed if not p.is_file()]
            if missing:
                self.skipped.append(str(missing[0]))
                continue
            self.samples.append((key, window))
        if self.skipped:
            print(f"KITTI2015: skipped {len(self.skipped)} of {len(keys)} frames with missing files under "
                  f"{self.root} (first: {self.skipped[0]})", file=sys.stderr)
        if not self.samples:
            hint = "; the neighbours come from data_scene_flow_multiview" if self.skipped else ""
            raise ValueError(f"{self.training}: no complete KITTI 2015 frame found{hint}")

    def _path(self, folder: str, name: str) -> Path:
        return self.training / folder / name

    def _image(self, key: int, k: int) -> Path:
        return self._path("image_2", f"{key:06d}_{k:02d}.png")

    def _calib_path(self, key: int) -> Path:
        return self._path("calib_cam_to_cam", f"{key:06d}.txt")

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> Clip:
        key, window = self.samples[index]
        frames = [read_rgb(self._image(key, k)) for k in window]
        native = tuple(frames[0].shape[-2:])
        for k, image in zip(window, frames):
            if tuple(image.shape[-2:]) != native:
                raise ValueError(f"{self._image(key, k)}: size {tuple(image.shape[-2:])} differs from the keyframe's")
        calib = read_calib_file(self._calib_path(key), {"P_rect_02": 12})
        K_native = intrinsics_from_projection(calib["P_rect_02"])

        disparity = read_png_scaled(self._path("disp_occ_0", f"{key:06d}_10.png"))
        objects = read_png_labels(self._path("obj_map", f"{key:06d}_10.png"))
        for name, array in (("disp_occ_0", disparity), ("obj_map", objects)):
            if array.shape != native:
                raise ValueError(f"{self._path(name, f'{key:06d}_10.png')}: size {array.shape} differs from the "
                                 f"image's {native}")
        valid = disparity > 0
        depth_native = np.where(valid, K_native[0] * BASELINE / np.where(valid, disparity, 1.0), 0.0)
        eval_depth = torch.from_numpy(depth_native.astype(np.float32))
        eval_dynamic = torch.from_numpy(objects > 0)

        view = ModelView.kitti(native, self.size)
        meta = {
            "dataset": "kitti2015",
            "sequence": f"{key:06d}",
            "frame": KEYFRAME,
            "frames": list(window),
            "gt": "disp_occ_0",
            "native_size": native,
            "eval_depth": eval_depth,
            "eval_dynamic": eval_dynamic,
            "eval_box": view.eval_box(),
            "eval_crop": "garg",
            "poses_valid": False,
        }
        return Clip(
            images=view.image(torch.stack(frames)),
            intrinsics=view.intrinsics(torch.from_numpy(K_native)).float(),
            poses=torch.eye(4).repeat(len(window), 1, 1),
            depth=view.nearest(eval_depth),
            dynamic=view.nearest(eval_dynamic),
            meta=meta,
        )
