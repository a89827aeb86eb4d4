"""Virtual KITTI 2: the published data set (and what ``deepv2cd synth`` writes) as :class:`Clip` windows.

Layout, names and units are the data set's own (version 2.0.3)::

    <root>/SceneXX/<variation>/frames/rgb/Camera_0/rgb_%05d.jpg
    <root>/SceneXX/<variation>/frames/depth/Camera_0/depth_%05d.png           uint16, centimetres, 65535 = sky
    <root>/SceneXX/<variation>/frames/instanceSegmentation/Camera_0/instancegt_%05d.png   trackID + 1
    <root>/SceneXX/<variation>/intrinsic.txt  "frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]"
    <root>/SceneXX/<variation>/extrinsic.txt  "frame cameraID r1,1 r1,2 r1,3 t1 ... t3 0 0 0 1" (world-to-camera)
    <root>/SceneXX/<variation>/bbox.txt       "... isMoving"

The archives may also be extracted side by side (``<root>/vkitti_2.0.3_rgb/SceneXX/...``,
``vkitti_2.0.3_depth``, ``vkitti_2.0.3_textgt``, ``vkitti_2.0.3_instanceSegmentation``); both are
found. ``deepv2cd synth`` adds ``frames/lidar/Camera_0/lidar_%05d.png`` (KITTI style: uint16 depth *
256, 0 = no return), read with ``gt="lidar"``.

Clips are N-frame windows centred on a keyframe (keyframe first). The paper's protocol drops
windows without camera motion and holds out 5% of the keyframes for testing (see :func:`split_of`).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from ..geometry import crop_intrinsics, resize_intrinsics
from .clip import Clip
from .vkitti2_files import (
    _resize_nearest,
    cover,
    read_depth,
    read_extrinsics,
    read_instances,
    read_intrinsics,
    read_lidar,
    read_moving,
    read_rgb,
    resize_sparse,
)

VARIATIONS = ("15-deg-left", "15-deg-right", "30-deg-left", "30-deg-right", "clone", "fog", "morning", "overcast",
              "rain", "sunset")

# The 95/5 split (paper, section 4.1): in every TEST_PERIOD frames of a scene, the keyframes
# TEST_START .. TEST_START + TEST_BLOCK - 1 are test windows, the same frame ids in every variation
# of the scene (variations share the geometry). Train windows sharing a frame with a test window
# are left out. Sequences shorter than TEST_PERIOD (as `deepv2cd synth` writes) go whole: scene
# numbers ending the twentieth (n % 20 == 19) are test.
TEST_PERIOD = 100
TEST_START = 50
TEST_BLOCK = 5
MIN_MOTION = 0.1  # metres: a window whose frames all lie closer to the keyframe camera is static
SPLITS = ("all", "train", "test")
GT_KINDS = ("dense", "lidar")


def scene_number(scene: str) -> int:
    digits = re.sub(r"\D", "", scene)
    return int(digits) if digits else 0


def split_of(scene: str, keyframe: int, length: int, frames: int) -> str:
    """``"train"``, ``"test"`` or ``"gap"`` (train window overlapping a test window) for a keyframe.

    Args:
        scene: ``"SceneXX"``.
        keyframe: frame id of the window's keyframe.
        length: number of frames of the sequence.
        frames: window length N.

    Example:
        >>> split_of("Scene01", 52, 447, 5), split_of("Scene01", 10, 447, 5), split_of("Scene01", 47, 447, 5)
        ('test', 'train', 'gap')
    """
    if length < TEST_PERIOD:
        return "test" if scene_number(scene) % 20 == 19 else "train"
    r = keyframe % TEST_PERIOD
    if TEST_START <= r < TEST_START + TEST_BLOCK:
        return "test"
    base = keyframe - r
    dist = min(abs(keyframe - np.clip(keyframe, b + TEST_START, b + TEST_START + TEST_BLOCK - 1))
               for b in (base - TEST_PERIOD, base, base + TEST_PERIOD))
    return "gap" if dist <= frames - 1 else "train"


def window(keyframe: int, frames: int) -> list[int]:
    """Frame ids of the N-frame window centred on ``keyframe``, keyframe first, then in time order."""
    before = (frames - 1) // 2
    ids = list(range(keyframe - before, keyframe - before + frames))
    ids.remove(keyframe)
    return [keyframe, *ids]


# --- the data set ---------------------------------------------------------------------------------


@dataclass
class _Sequence:
    scene: str
    variation: str
    frames: list[int]
    poses: dict[int, np.ndarray]
    intrinsics: dict[int, np.ndarray]
    rgb: Path
    depth: Path
    instances: Path | None
    lidar: Path | None
    bbox: Path | None


def _roots(root: Path, kind: str) -> list[Path]:
    """Folders holding ``SceneXX`` for one archive: the root itself and ``vkitti_2*_<kind>``."""
    return [root, *sorted(p for p in root.glob(f"vkitti_2*_{kind}") if p.is_dir())]


def _find(root: Path, kind: str, rel: Path) -> Path | None:
    for base in _roots(root, kind):
        if (base / rel).exists():
            return base / rel
    return None


class VKITTI2(Dataset):
    """Virtual KITTI 2 windows as :class:`Clip` (also reads what ``deepv2cd synth`` writes).

    Args:
        root: the data-set root (see the module docstring for the layouts found).
        scenes: scene names (``"Scene01"`` or ``1``) to use; default all present.
        variations: variation names (``"clone"``, ``"fog"``, ...); default all present.
        frames: window length N (keyframe first, then the others in time order).
        gt: ``"dense"`` (the depth PNGs) or ``"lidar"`` (the simulated scan ``deepv2cd synth``
            writes; the real data set has none). ``depth_dense`` always holds the dense map.
        split: ``"all"``, ``"train"`` or ``"test"`` (see :func:`split_of`).
        size: ``(H, W)`` to bring the frames to: scaled uniformly to cover it, surplus rows cut from
            the top and columns from both sides (see :func:`cover`; e.g. 375 x 1242 -> 192 x 1088 like
            the KITTI protocol); images bilinear with antialiasing, dense depth and masks nearest,
            sparse depth by moving each point; intrinsics follow. None keeps the native size.
        filter_static: drop windows whose cameras all lie within ``min_motion`` of the keyframe's.
        camera: 0 (left) or 1 (right).
        min_motion: metres, see ``filter_static``.

    Raises:
        FileNotFoundError: the root, a sequence's text files, image folders or single frames are
            missing (the message names the file).
        ValueError: a malformed text file, unknown scene or variation, bad arguments.

    Example:
        >>> ds = VKITTI2("/data/vkitti2", scenes=["Scene01"], variations=["clone"], split="test")  # doctest: +SKIP
        >>> clip = ds[0]                                                                           # doctest: +SKIP
    """

    def __init__(self, root, scenes=None, variations=None, frames: int = 5, gt: str = "dense", split: str = "all",
                 size: tuple[int, int] | None = None, filter_static: bool = True, camera: int = 0,
                 min_motion: float = MIN_MOTION):
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"root: {self.root} does not exist or is not a folder")
        if int(frames) < 1:
            raise ValueError(f"frames: expected at least 1, got {frames}")
        if gt not in GT_KINDS:
            raise ValueError(f"gt: expected one of {', '.join(GT_KINDS)}, got {gt!r}")
        if split not in SPLITS:
            raise ValueError(f"split: expected one of {', '.join(SPLITS)}, got {split!r}")
        if camera not in (0, 1):
            raise ValueError(f"camera: expected 0 or 1, got {camera!r}")
        if size is not None:
            size = tuple(int(v) for v in size)
            if len(size) != 2 or min(size) < 1:
                raise ValueError(f"size: expected (height, width), got {size!r}")
        self.frames, self.gt, self.split, self.size, self.camera = int(frames), gt, split, size, camera
        self.filter_static, self.min_motion = bool(filter_static), float(min_motion)
        self.sequences = self._discover(scenes, variations)
        self.windows: list[tuple[int, int]] = []
        for si, seq in enumerate(self.sequences):
            present = set(seq.frames)
            for k in seq.frames:
                ids = window(k, self.frames)
                if not all(f in present for f in ids):
                    continue
                if self.filter_static and self.frames > 1:
                    c = {f: -seq.poses[f][:3, :3].T @ seq.poses[f][:3, 3] for f in ids}
                    if max(np.linalg.norm(c[f] - c[k]) for f in ids[1:]) < self.min_motion:
                        continue
                part = split_of(seq.scene, k, len(seq.frames), self.frames)
                if split == "all" or part == split:
                    self.windows.append((si, k))
        self._moving: dict[int, dict[int, set[int]]] = {}

    # -- discovery --

    def _discover(self, scenes, variations) -> list[_Sequence]:
        cam = f"Camera_{self.camera}"
        found: dict[str, set[str]] = {}
        for base in _roots(self.root, "rgb"):
            for sdir in base.glob("Scene*"):
                if not (sdir.is_dir() and re.fullmatch(r"Scene\d+", sdir.name)):
                    continue
                for vdir in sdir.iterdir():
                    if (vdir / "frames" / "rgb" / cam).is_dir():
                        found.setdefault(sdir.name, set()).add(vdir.name)
        if not found:
            raise FileNotFoundError(
                f"root: {self.root} is not a Virtual KITTI 2 tree (no SceneXX/<variation>/frames/rgb/{cam} folder)")
        names = sorted(found, key=scene_number)
        if scenes is not None:
            wanted = [s if isinstance(s, str) else f"Scene{int(s):02d}" for s in scenes]
            missing = [s for s in wanted if s not in found]
            if missing:
                raise ValueError(f"scenes: {', '.join(missing)} not in {self.root} (found {', '.join(names)})")
            names = [s for s in names if s in wanted]
        all_vars = sorted(set().union(*found.values()))
        if variations is not None:
            missing = [v for v in variations if v not in all_vars]
            if missing:
                raise ValueError(f"variations: {', '.join(missing)} not in {self.root} (found {', '.join(all_vars)})")
        out = []
        for scene in names:
            for var in sorted(found[scene]):
                if variations is not None and var not in variations:
                    continue
                out.append(self._sequence(scene, var))
        return out

    def _sequence(self, scene: str, var: str) -> _Sequence:
        cam = f"Camera_{self.camera}"
        rel = Path(scene) / var
        text = _find(self.root, "textgt", rel / "extrinsic.txt")
        if text is None:
            raise FileNotFoundError(f"{self.root / rel / 'extrinsic.txt'}: missing (camera poses of {scene}/{var}; "
                                    "extract vkitti_2.0.3_textgt into the root)")
        text = text.parent
        poses = read_extrinsics(text / "extrinsic.txt", self.camera)
        intr = read_intrinsics(text / "intrinsic.txt", self.camera)
        rgb = _find(self.root, "rgb", rel / "frames" / "rgb" / cam)
        depth = _find(self.root, "depth", rel / "frames" / "depth" / cam)
        if depth is None:
            raise FileNotFoundError(f"{self.root / rel / 'frames' / 'depth' / cam}: missing (depth of {scene}/{var}; "
                                    "extract vkitti_2.0.3_depth into the root)")
        inst = _find(self.root, "instanceSegmentation", rel / "frames" / "instanceSegmentation" / cam)
        lidar = _find(self.root, "lidar", rel / "frames" / "lidar" / cam)
        if self.gt == "lidar" and lidar is None:
            raise FileNotFoundError(f"{self.root / rel / 'frames' / 'lidar' / cam}: missing (gt='lidar' needs the "
                                    "simulated scans that `deepv2cd synth` writes; the published data set has none)")
        frames = sorted(poses)
        missing_intr = [f for f in frames if f not in intr]
        if missing_intr:
            raise ValueError(f"{text / 'intrinsic.txt'}: no row for frame {missing_intr[0]} of camera {self.camera}")
        checks = [(rgb, "rgb_{:05d}.jpg"), (depth, "depth_{:05d}.png")]
        if self.gt == "lidar":
            checks.append((lidar, "lidar_{:05d}.png"))
        for folder, pattern in checks:
            have = set(os.listdir(folder))
            lost = [f for f in frames if pattern.format(f) not in have]
            if lost:
                raise FileNotFoundError(
                    f"{folder / pattern.format(lost[0])}: missing ({len(lost)} of {len(frames)} frames listed in "
                    f"{text / 'extrinsic.txt'} have no file here; incomplete tree?)")
        bbox = text / "bbox.txt"
        return _Sequence(scene, var, frames, poses, intr, rgb, depth, inst, lidar, bbox if bbox.is_file() else None)

    # -- items --

    def __len__(self) -> int:
        return len(self.windows)

    def _moving_tracks(self, si: int, frame: int) -> set[int] | None:
        seq = self.sequences[si]
        if seq.bbox is None:
            return None
        if si not in self._moving:
            self._moving[si] = read_moving(seq.bbox, self.camera)
        return self._moving[si].get(frame, set())

    def __getitem__(self, index: int) -> Clip:
        if not -len(self) <= index < len(self):
            raise IndexError(f"index {index} out of range for VKITTI2 with {len(self)} windows")
        si, k = self.windows[index]
        seq = self.sequences[si]
        ids = window(k, self.frames)
        images = [read_rgb(seq.rgb / f"rgb_{f:05d}.jpg") for f in ids]
        shapes = {im.shape for im in images}
        if len(shapes) > 1:
            raise ValueError(f"{seq.rgb}: frames {ids} differ in size: {sorted(shapes)}")
        h, w = images[0].shape[:2]
        dense = read_depth(seq.depth / f"depth_{k:05d}.png")
        if dense.shape != (h, w):
            raise ValueError(f"{seq.depth / f'depth_{k:05d}.png'}: size {dense.shape} differs from the image {(h, w)}")
        dynamic = None
        moving = self._moving_tracks(si, k)
        inst_path = None if seq.instances is None else seq.instances / f"instancegt_{k:05d}.png"
        if moving is not None and inst_path is not None and inst_path.is_file():
            inst = read_instances(inst_path)
            dynamic = torch.from_numpy((inst > 0) & np.isin(inst - 1, sorted(moving)))
        img = torch.from_numpy(np.stack(images).transpose(0, 3, 1, 2).copy())
        K = torch.from_numpy(seq.intrinsics[k].astype(np.float32))
        dense_t = torch.from_numpy(dense)
        sparse = None
        if self.gt == "lidar":
            sparse = torch.from_numpy(read_lidar(seq.lidar / f"lidar_{k:05d}.png"))
        if self.size is not None and self.size != (h, w):
            (rh, rw), top, left = cover(self.size, (h, w))
            H, W = self.size
            img = F.interpolate(img, size=(rh, rw), mode="bilinear", align_corners=False, antialias=True)
            img = img.clamp(0, 255)[..., top:top + H, left:left + W]
            K = crop_intrinsics(resize_intrinsics(K, (h, w), (rh, rw)), top, left)
            dense_t = _resize_nearest(dense_t, (rh, rw))[top:top + H, left:left + W]
            if sparse is not None:
                sparse = resize_sparse(sparse, (rh, rw))[top:top + H, left:left + W]
            if dynamic is not None:
                dynamic = _resize_nearest(dynamic, (rh, rw))[top:top + H, left:left + W] > 0.5
        poses = torch.from_numpy(np.stack([seq.poses[f] for f in ids]).astype(np.float32))
        meta = {"dataset": "vkitti2", "scene": seq.scene, "variation": seq.variation,
                "sequence": f"{seq.scene}/{seq.variation}", "keyframe": k, "frame_ids": ids, "gt": self.gt,
                "split": split_of(seq.scene, k, len(seq.frames), self.frames), "camera": self.camera}
        return Clip(images=img, intrinsics=K, poses=poses, depth=dense_t.clone() if sparse is None else sparse,
                    depth_dense=dense_t, dynamic=dynamic, meta=meta)

    def __repr__(self) -> str:
        return (f"VKITTI2(root={str(self.root)!r}, sequences={len(self.sequences)}, windows={len(self)}, "
                f"frames={self.frames}, gt={self.gt!r}, split={self.split!r})")
