"""Cityscapes test set, Manydepth's zero-shot protocol: 1525 frames with depth from disparity.

The root is the Cityscapes download as it unpacks::

    ROOT/leftImg8bit/test/<city>/<city>_<seq>_<frame>_leftImg8bit.png            keyframe, 2048 x 1024
    ROOT/leftImg8bit_sequence/test/<city>/<city>_<seq>_<frame +- k>_leftImg8bit.png   neighbours (17 Hz)
    ROOT/camera/test/<city>/<city>_<seq>_<frame>_camera.json                      fx, fy, u0, v0, baseline
    ROOT/disparity/test/<city>/<city>_<seq>_<frame>_disparity.png                 uint16

(``camera_trainvaltest/camera/...`` and ``disparity_trainvaltest/disparity/...``, the zips' own
top folders, are read as well.) As Manydepth does, the bottom 25% of every image (the ego car) is
cropped and the rest resized to the model's size; the intrinsics follow. Depth is
``baseline * fx / d`` with ``d = (p - 1) / 256`` for stored values ``p > 0`` (Cityscapes'
disparity encoding; ``p = 0`` is invalid). The native ground truth stays in ``meta["eval_depth"]``
(``[1024, 2048]``); the evaluation then keeps the crop box's rows 256..768 and columns 192..1856
of the native image (``meta["eval_crop"] = "cityscapes"``). There are no poses: identities,
``meta["poses_valid"] = False``.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from .clip import Clip
from .raster import read_png_uint16, read_rgb
from .splits import CityscapesFrame, parse_cityscapes_split, window_offsets
from .view import ModelView

DEFAULT_SPLIT_FILES = ("cityscapes_test_files.txt", "splits/cityscapes/test_files.txt")


def read_camera_json(path: str | os.PathLike) -> dict[str, float]:
    """``fx, fy, u0, v0, baseline`` of a Cityscapes ``*_camera.json``.

    Raises:
        FileNotFoundError / ValueError: a missing file or key, naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: camera file not found")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        out = {k: float(data["intrinsic"][k]) for k in ("fx", "fy", "u0", "v0")}
        out["baseline"] = float(data["extrinsic"]["baseline"])
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: not a Cityscapes camera file (needs intrinsic fx, fy, u0, v0 and "
                         f"extrinsic baseline): {exc!r}") from exc
    return out


def disparity_to_depth(stored: np.ndarray, fx: float, baseline: float) -> np.ndarray:
    """Cityscapes disparity PNG values -> depth in metres: ``baseline * fx / ((p - 1) / 256)``, 0 where ``p <= 1``."""
    d = (stored.astype(np.float64) - 1.0) / 256.0
    valid = stored > 1
    return np.where(valid, baseline * fx / np.where(valid, d, 1.0), 0.0).astype(np.float32)


class Cityscapes(Dataset):
    """Cityscapes test frames (zero-shot evaluation) as clips centred on the annotated frame.

    Args:
        root: Cityscapes root (see the module docstring).
        split_file: Manydepth's ``splits/cityscapes/test_files.txt`` (1525 frames). When None, a
            ``cityscapes_test_files.txt`` in the root is used, else every image of ``leftImg8bit/test``.
        frames: clip length N.
        size: model input ``(H, W)``; the default keeps the crop's aspect (768 x 2048 -> 192 x 512,
            Manydepth's input size).
        stride: frames between neighbours in ``leftImg8bit_sequence`` (17 Hz; 2 is Manydepth's
            step to its previous frame and near KITTI's 10 Hz spacing).
        split: only ``"test"``.

    Example:
        >>> data = Cityscapes("/data/cityscapes", split_file="test_files.txt")   # doctest: +SKIP
        >>> clip = data[0]; clip.images.shape, clip.meta["eval_box"]            # doctest: +SKIP
        (torch.Size([5, 3, 192, 512]), (0.0, 0.0, 768.0, 2048.0))
    """

    def __init__(self, root: str | os.PathLike, split_file: str | os.PathLike | None = None, frames: int = 5,
                 size: tuple[int, int] = (192, 512), stride: int = 2, split: str = "test") -> None:
        if split != "test":
            raise ValueError(f"split: Cityscapes is read as Manydepth's zero-shot 'test' split, got {split!r}")
        if frames < 1:
            raise ValueError(f"frames: expected at least 1, got {frames}")
        if stride < 1:
            raise ValueError(f"stride: expected at least 1, got {stride}")
        if len(size) != 2 or min(size) <= 0:
            raise ValueError(f"size: expected a positive (height, width), got {size}")
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"{self.root}: Cityscapes root folder not found")
        if not (self.root / "leftImg8bit" / "test").is_dir():
            raise ValueError(f"{self.root}: not a Cityscapes root (expected leftImg8bit/test/<city>/)")
        self.frames, self.size, self.stride = int(frames), (int(size[0]), int(size[1])), int(stride)
        self.split_file = Path(split_file) if split_file is not None else self._default_split()
        entries = parse_cityscapes_split(self.split_file) if self.split_file else self._all_test_images()
        self.samples: list[CityscapesFrame] = []
        self.skipped: list[str] = []
        for entry in entries:
            missing = [p for p in self._needed(entry) if not p.is_file()]
            if missing:
                self.skipped.append(str(missing[0]))
            else:
                self.samples.append(entry)
        if self.skipped:
            print(f"Cityscapes: skipped {len(self.skipped)} of {len(entries)} frames with missing files under "
                  f"{self.root} (first: {self.skipped[0]})", file=sys.stderr)
        if not self.samples:
            raise ValueError(f"{self.root}: no complete Cityscapes test frame found "
                             "(needs leftImg8bit, leftImg8bit_sequence, camera and disparity)")

    # -- files ---------------------------------------------------------------------------------------

    def _default_split(self) -> Path | None:
        for name in DEFAULT_SPLIT_FILES:
            if (self.root / name).is_file():
                return self.root / name
        return None

    def _all_test_images(self) -> list[CityscapesFrame]:
        suffix = "_leftImg8bit.png"
        out = []
        for city in sorted(p for p in (self.root / "leftImg8bit" / "test").iterdir() if p.is_dir()):
            for image in sorted(city.glob(f"*{suffix}")):
                out.append(CityscapesFrame(city.name, image.name[: -len(suffix)]))
        return out

    def _first(self, *candidates: Path) -> Path:
        for path in candidates:
            if path.is_file():
                return path
        return candidates[0]

    def image_path(self, entry: CityscapesFrame, offset: int = 0) -> Path:
        if offset == 0:
            return self.root / "leftImg8bit" / "test" / entry.city / f"{entry.name}_leftImg8bit.png"
        return self.root / "leftImg8bit_sequence" / "test" / entry.city / f"{entry.offset(offset)}_leftImg8bit.png"

    def camera_path(self, entry: CityscapesFrame) -> Path:
        tail = Path("test") / entry.city / f"{entry.name}_camera.json"
        return self._first(self.root / "camera" / tail, self.root / "camera_trainvaltest" / "camera" / tail)

    def disparity_path(self, entry: CityscapesFrame) -> Path:
        tail = Path("test") / entry.city / f"{entry.name}_disparity.png"
        return self._first(self.root / "disparity" / tail, self.root / "disparity_trainvaltest" / "disparity" / tail)

    def _offsets(self) -> list[int]:
        return [k * self.stride for k in window_offsets(self.frames)]

    def _needed(self, entry: CityscapesFrame) -> list[Path]:
        return [*(self.image_path(entry, k) for k in self._offsets()), self.camera_path(entry),
                self.disparity_path(entry)]

    # -- items ---------------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> Clip:
        entry = self.samples[index]
        offsets = self._offsets()
        frames = [read_rgb(self.image_path(entry, k)) for k in offsets]
        native = tuple(frames[0].shape[-2:])
        for k, image in zip(offsets, frames):
            if tuple(image.shape[-2:]) != native:
                raise ValueError(f"{self.image_path(entry, k)}: size {tuple(image.shape[-2:])} differs from the "
                                 f"keyframe's {native}")
        camera = read_camera_json(self.camera_path(entry))
        stored = read_png_uint16(self.disparity_path(entry))
        if stored.shape != native:
            raise ValueError(f"{self.disparity_path(entry)}: size {stored.shape} differs from the image's {native}")
        eval_depth = torch.from_numpy(disparity_to_depth(stored, camera["fx"], camera["baseline"]))

        h0, w0 = native
        # Manydepth keeps the top h * 3 // 4 rows: the bottom quarter shows the ego car.
        view = ModelView(native, self.size, crop=(0, 0, h0 * 3 // 4, w0))
        K_native = torch.tensor([camera["fx"], camera["fy"], camera["u0"], camera["v0"]], dtype=torch.float64)
        meta = {
            "dataset": "cityscapes",
            "sequence": f"{entry.city}_{entry.sequence}",
            "city": entry.city,
            "name": entry.name,
            "frame": entry.frame,
            "frames": [entry.frame + k for k in offsets],
            "gt": "disparity",
            "native_size": native,
            "eval_depth": eval_depth,
            "eval_box": view.eval_box(),
            "eval_crop": "cityscapes",
            "poses_valid": False,
        }
        return Clip(
            images=view.image(torch.stack(frames)),
            intrinsics=view.intrinsics(K_native).float(),
            poses=torch.eye(4).repeat(len(offsets), 1, 1),
            depth=view.nearest(eval_depth),
            meta=meta,
        )
