"""Split files of the real data sets, as they are published, and the frame windows of a clip.

Four published formats are read:

=====================================  ==========================================================
format                                 example line
=====================================  ==========================================================
Monodepth2 frame list (Eigen, Zhou,    ``2011_09_26/2011_09_26_drive_0002_sync 0000000069 l``
benchmark; frame padded or not)        ``2011_09_26/2011_09_26_drive_0002_sync 69 l``
DeepV2D frame list                     ``2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000069.png``
DeepV2D scene list                     ``2011_09_26_drive_0028``
Manydepth Cityscapes list              ``leverkusen leverkusen_000039_000019``
=====================================  ==========================================================

A KITTI split file holds either frames or whole drives (scenes); a scene stands for every frame of
that drive, which is how DeepV2D builds its training set.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

# KITTI numbers its drives (drive_0002); a drive renamed by its user keeps letters and digits
_DRIVE = r"(?P<date>\d{4}_\d{2}_\d{2})_drive_(?P<num>\d{4}|[0-9A-Za-z]+)"
_DATE_DIR = r"(?P<date_dir>\d{4}_\d{2}_\d{2})"
_MONODEPTH2 = re.compile(rf"^{_DATE_DIR}/{_DRIVE}_sync\s+(?P<frame>\d+)(?:\s+(?P<side>[lr]))?$")
_DEEPV2D = re.compile(rf"^{_DATE_DIR}/{_DRIVE}_sync/image_0(?P<cam>[23])/data/(?P<frame>\d+)\.png$")
_SCENE = re.compile(rf"^{_DRIVE}$")
_CITYSCAPES = re.compile(r"^(?P<city>[a-z-]+)\s+(?P<name>(?P=city)_(?P<seq>\d{6})_(?P<frame>\d{6}))$")


@dataclass(frozen=True)
class KittiFrame:
    """One frame of a KITTI raw drive.

    Attributes:
        date: recording day, ``"2011_09_26"``.
        drive: drive name without ``_sync``, ``"2011_09_26_drive_0002"``.
        frame: frame index in the drive.
        camera: 2 (left colour camera) or 3 (right).
    """

    date: str
    drive: str
    frame: int
    camera: int = 2

    @property
    def drive_dir(self) -> str:
        """The drive's folder relative to the KITTI raw root, ``"2011_09_26/2011_09_26_drive_0002_sync"``."""
        return f"{self.date}/{self.drive}_sync"


@dataclass(frozen=True)
class KittiSplit:
    """A parsed KITTI split file: a list of frames, or a list of drives (scenes), never both."""

    path: Path
    frames: tuple[KittiFrame, ...] = ()
    scenes: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.frames) if self.frames else len(self.scenes)


@dataclass(frozen=True)
class CityscapesFrame:
    """One Cityscapes frame: ``city`` and ``name`` = ``<city>_<sequence %06d>_<frame %06d>``."""

    city: str
    name: str

    @property
    def sequence(self) -> str:
        return self.name.split("_")[-2]

    @property
    def frame(self) -> int:
        return int(self.name.split("_")[-1])

    def offset(self, k: int) -> str:
        """The name of the frame ``k`` steps away in the same sequence."""
        return f"{self.city}_{self.sequence}_{self.frame + k:06d}"


def _lines(path: str | os.PathLike) -> list[tuple[int, str]]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: split file not found")
    out = []
    with open(path, encoding="utf-8") as f:
        for number, raw in enumerate(f, start=1):
            # DeepV2D reads its lists with csv.reader and keeps the first column.
            line = raw.split(",")[0].strip()
            if line and not line.startswith("#"):
                out.append((number, line))
    return out


def parse_kitti_split(path: str | os.PathLike) -> KittiSplit:
    """Parse a KITTI raw split file in the Monodepth2 or DeepV2D format (frames or scenes).

    Args:
        path: the split file.

    Returns:
        :class:`KittiSplit` with ``frames`` (in file order) or ``scenes``.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: a line in none of the formats, or a file mixing frames and scenes.

    Example:
        >>> split = parse_kitti_split("splits/eigen/test_files.txt")   # doctest: +SKIP
        >>> len(split), split.frames[0]                                # doctest: +SKIP
        (697, KittiFrame(date='2011_09_26', drive='2011_09_26_drive_0002', frame=69, camera=2))
    """
    frames: list[KittiFrame] = []
    scenes: list[str] = []
    for number, line in _lines(path):
        m = _MONODEPTH2.match(line) or _DEEPV2D.match(line)
        if m and m["date_dir"] == m["date"]:
            if "cam" in m.groupdict():
                camera = int(m["cam"])
            else:
                camera = 3 if m["side"] == "r" else 2
            frames.append(KittiFrame(m["date"], f"{m['date']}_drive_{m['num']}", int(m["frame"]), camera))
            continue
        m = _SCENE.match(line)
        if m:
            scenes.append(line)
            continue
        raise ValueError(
            f"{path}:{number}: cannot read {line!r} as a KITTI split line (expected "
            "'<date>/<drive>_sync <frame> l', '<date>/<drive>_sync/image_02/data/<frame>.png' or '<date>_drive_<NNNN>')"
        )
    if frames and scenes:
        raise ValueError(f"{path}: mixes frame lines and scene lines; a split file holds one kind")
    return KittiSplit(Path(path), tuple(frames), tuple(scenes))


def parse_cityscapes_split(path: str | os.PathLike) -> list[CityscapesFrame]:
    """Parse a Cityscapes split file in Manydepth's format (``<city> <city>_<seq>_<frame>``).

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: a line in another format.

    Example:
        >>> frames = parse_cityscapes_split("splits/cityscapes/test_files.txt")   # doctest: +SKIP
        >>> len(frames), frames[0].name                                          # doctest: +SKIP
        (1525, 'leverkusen_000039_000019')
    """
    out = []
    for number, line in _lines(path):
        m = _CITYSCAPES.match(line)
        if not m:
            raise ValueError(f"{path}:{number}: cannot read {line!r} as a Cityscapes split line "
                             "(expected '<city> <city>_<sequence>_<frame>')")
        out.append(CityscapesFrame(m["city"], m["name"]))
    return out


def window_offsets(frames: int) -> list[int]:
    """Frame offsets of a clip of ``frames`` frames centred on its keyframe, keyframe first.

    The other frames follow in temporal order, as DeepV2D orders them: 5 frames give
    ``[0, -2, -1, 1, 2]``; an even count puts the extra frame after the keyframe.

    Example:
        >>> window_offsets(5), window_offsets(2)
        ([0, -2, -1, 1, 2], [0, 1])
    """
    if frames < 1:
        raise ValueError(f"frames: expected at least 1, got {frames}")
    before = (frames - 1) // 2
    after = frames - 1 - before
    return [0, *range(-before, 0), *range(1, after + 1)]


def clamp_window(keyframe: int, frames: int, length: int) -> list[int]:
    """Frame indices of the window around ``keyframe``, clamped to ``[0, length - 1]`` (DeepV2D's rule).

    Near the ends of a sequence the clamped indices repeat the first or last frame.

    Example:
        >>> clamp_window(0, 5, 10)
        [0, 0, 0, 1, 2]
    """
    if not 0 <= keyframe < length:
        raise ValueError(f"keyframe: expected an index in [0, {length}), got {keyframe}")
    return [min(max(keyframe + k, 0), length - 1) for k in window_offsets(frames)]
