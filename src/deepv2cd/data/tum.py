"""TUM RGB-D sequences (Sturm et al., IROS 2012) as clips: real recordings, and what ``deepv2cd synth`` writes.

A sequence folder in the published layout::

    SEQ/rgb/1305031102.175304.png        640 x 480 colour
    SEQ/depth/1305031102.160407.png      16-bit PNG, 5000 per metre, 0 = no depth
    SEQ/rgb.txt  depth.txt               "timestamp filename" lines, "#" comments
    SEQ/groundtruth.txt                  "timestamp tx ty tz qx qy qz qw" (camera-to-world, motion capture)
    SEQ/intrinsics.txt                   optional: fx fy cx cy (what ``deepv2cd synth`` writes)

Colour, depth and ground truth come from unsynchronised sensors: each colour frame is paired with a
depth map and a pose by **TUM's association rule** (``associate.py`` of the benchmark tools): every
pair of time stamps closer than ``max_difference`` seconds is a candidate, candidates are taken in
order of increasing difference, and each time stamp is used at most once.

Intrinsics: from ``intrinsics=`` (4 numbers or a file), else ``SEQ/intrinsics.txt``, else the
published values of the sensor named in the folder (``freiburg1``/``2``/``3``; the ROS default for
none). The published calibration of the Freiburg 1 and 2 colour cameras includes a lens distortion
that moves the corners of the 640 x 480 frames by 20-24 pixels. The frames, and the depth maps
registered to them, are undistorted before anything else
(:func:`deepv2cd.geometry.distortion.undistort_image`, the depth by nearest neighbour) to the pinhole
camera of the same principal point and the least zoom that leaves no pixel empty (6 % for
Freiburg 1, 5 % for Freiburg 2: :func:`~deepv2cd.geometry.distortion.inner_intrinsics`). An
intrinsics file of nine numbers adds the coefficients ``k1 k2 p1 p2 k3`` of its own camera.

A clip is the window of N associated frames centred on the keyframe, ``stride`` frames apart,
clamped at the ends of the sequence, keyframe first.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from ..geometry.camera import resize_intrinsics
from ..geometry.distortion import has_distortion, pinhole_lens, resample
from ..io.poses import read_poses_tum
from .clip import Clip
from .raster import read_png_uint16, read_rgb, resize_antialiased, resize_nearest
from .splits import window_offsets

DEPTH_SCALE = 5000.0  # TUM's depth PNGs: value / 5000 = metres

# Published intrinsics of the TUM RGB-D sensors (fx, fy, cx, cy) at 640 x 480; "ros" is the ROS
# default the benchmark's documentation gives for the pre-registered depth.
TUM_INTRINSICS = {
    "fr1": (517.3, 516.5, 318.6, 255.3),
    "fr2": (520.9, 521.0, 325.1, 249.7),
    "fr3": (535.4, 539.2, 320.1, 247.6),
    "ros": (525.0, 525.0, 319.5, 239.5),
}
# Their lens distortion (k1, k2, p1, p2, k3, OpenCV's model) as the benchmark publishes it; the
# Freiburg 3 frames are already undistorted, and the ROS default has none.
TUM_DISTORTION = {
    "fr1": (0.2624, -0.9531, -0.0054, 0.0026, 1.1633),
    "fr2": (0.2312, -0.7849, -0.0033, -0.0001, 0.9172),
    "fr3": (0.0, 0.0, 0.0, 0.0, 0.0),
    "ros": (0.0, 0.0, 0.0, 0.0, 0.0),
}
NO_DISTORTION = (0.0, 0.0, 0.0, 0.0, 0.0)
TUM_SIZE = (480, 640)
_SENSOR = re.compile(r"(?:freiburg|fr)([123])")


def read_file_list(path: str | os.PathLike) -> dict[float, list[str]]:
    """A TUM list file (``rgb.txt``, ``depth.txt``, ``groundtruth.txt``): ``{timestamp: [values...]}``.

    Raises:
        FileNotFoundError: no such file. ValueError: a line that does not start with a number.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: TUM list file not found")
    out: dict[float, list[str]] = {}
    for n, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        parts = line.replace(",", " ").split()
        if not parts or parts[0].startswith("#"):
            continue
        try:
            out[float(parts[0])] = parts[1:]
        except ValueError:
            raise ValueError(f"{path}:{n}: expected 'timestamp value ...', got {line!r}") from None
    return out


def associate(first: list[float] | np.ndarray, second: list[float] | np.ndarray, offset: float = 0.0,
              max_difference: float = 0.02) -> list[tuple[float, float]]:
    """Pair time stamps as TUM's ``associate.py`` does: closest pairs first, each stamp used once.

    Args:
        first, second: time stamps (seconds).
        offset: added to ``second`` before comparing.
        max_difference: largest accepted ``|a - (b + offset)|``.

    Returns:
        ``(a, b)`` pairs sorted by ``a``.

    Example:
        >>> associate([0.0, 1.0, 2.0], [0.01, 1.5, 2.005])
        [(0.0, 0.01), (2.0, 2.005)]
    """
    a = np.sort(np.asarray(list(first), dtype=np.float64))
    b = np.sort(np.asarray(list(second), dtype=np.float64))
    candidates = []
    if len(a) and len(b):
        shifted = b + offset
        lo = np.searchsorted(shifted, a - max_difference, side="left")
        hi = np.searchsorted(shifted, a + max_difference, side="right")
        for i, (start, stop) in enumerate(zip(lo, hi)):
            for j in range(start, stop):
                diff = abs(a[i] - shifted[j])
                if diff < max_difference:
                    candidates.append((diff, i, j))
    candidates.sort()
    used_a, used_b, pairs = set(), set(), []
    for _, i, j in candidates:
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            pairs.append((float(a[i]), float(b[j])))
    return sorted(pairs)


def sequence_intrinsics(folder: Path, intrinsics=None) -> tuple[np.ndarray, str, np.ndarray]:
    """``([fx, fy, cx, cy] at the native size, where they came from, [k1, k2, p1, p2, k3])`` for a
    sequence folder (the distortion is zero unless the published calibration or the file has one)."""
    def published(key: str):
        return (np.asarray(TUM_INTRINSICS[key], dtype=np.float64), f"published {key}",
                np.asarray(TUM_DISTORTION[key], dtype=np.float64))

    if intrinsics is not None:
        if isinstance(intrinsics, str) and intrinsics in TUM_INTRINSICS:
            return published(intrinsics)
        if isinstance(intrinsics, (str, os.PathLike)):
            values, dist = _read_intrinsics_file(Path(intrinsics))
            return values, str(intrinsics), dist
        values = np.asarray(intrinsics, dtype=np.float64).reshape(-1)
        if values.size != 4 or not np.all(values[:2] > 0):
            raise ValueError(f"intrinsics: expected fx, fy, cx, cy with fx, fy > 0, got {list(values)}")
        return values, "given", np.asarray(NO_DISTORTION)
    if (folder / "intrinsics.txt").is_file():
        values, dist = _read_intrinsics_file(folder / "intrinsics.txt")
        return values, str(folder / "intrinsics.txt"), dist
    m = _SENSOR.search(folder.name.lower())
    return published(f"fr{m.group(1)}" if m else "ros")


def _read_intrinsics_file(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``fx fy cx cy`` and, if nine numbers, ``k1 k2 p1 p2 k3`` (zeros otherwise)."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: intrinsics file not found")
    try:
        values = np.array([float(v) for v in path.read_text().replace(",", " ").split()], dtype=np.float64)
    except ValueError:
        raise ValueError(f"{path}: expected four numbers fx fy cx cy (and optionally k1 k2 p1 p2 k3)") from None
    if values.size not in (4, 9) or not np.all(values[:2] > 0) or not np.isfinite(values).all():
        raise ValueError(f"{path}: expected four numbers fx fy cx cy with fx, fy > 0 (and optionally the five "
                         f"distortion coefficients k1 k2 p1 p2 k3), got {values.size} values")
    return values[:4], (values[4:] if values.size == 9 else np.asarray(NO_DISTORTION))


def read_tum_depth(path: str | os.PathLike, size: tuple[int, int] | None = None) -> np.ndarray:
    """A TUM depth PNG as float32 metres (``value / 5000``, 0 = none); ``size`` = the expected ``(h, w)``.

    Raises:
        ValueError: not a 16-bit single-channel PNG, or another size than the colour frames.
    """
    raw = read_png_uint16(path)
    if size is not None and tuple(raw.shape) != tuple(size):
        raise ValueError(f"{path}: depth map of size {raw.shape[1]}x{raw.shape[0]}, the colour frames are "
                         f"{size[1]}x{size[0]}")
    return (raw.astype(np.float32) / np.float32(DEPTH_SCALE)).astype(np.float32)


@dataclass(frozen=True)
class _Frame:
    rgb: Path
    depth: Path | None
    pose: np.ndarray  # world-to-camera [4, 4]
    time: float


@dataclass
class TUMSequence:
    """One sequence's associated frames (colour, depth, pose) and its intrinsics."""

    folder: Path
    frames: list[_Frame]
    intrinsics: np.ndarray
    intrinsics_source: str
    distortion: np.ndarray  # k1, k2, p1, p2, k3 (zeros: a pinhole)

    @classmethod
    def read(cls, folder: str | os.PathLike, intrinsics=None, max_difference: float = 0.02,
             depth: bool = True) -> TUMSequence:
        folder = Path(folder)
        if not folder.is_dir():
            raise FileNotFoundError(f"{folder}: TUM RGB-D sequence folder not found")
        gt_file = folder / "groundtruth.txt"
        if not gt_file.is_file():
            raise FileNotFoundError(f"{gt_file}: missing (a TUM RGB-D sequence needs its ground-truth "
                                    "trajectory, 'timestamp tx ty tz qx qy qz qw' lines)")
        rgb = read_file_list(folder / "rgb.txt")
        if not rgb:
            raise ValueError(f"{folder / 'rgb.txt'}: lists no frames")
        stamps, poses = read_poses_tum(gt_file)
        if not len(stamps):
            raise ValueError(f"{gt_file}: holds no poses")
        pose_at = dict(zip(stamps.tolist(), poses.numpy()))
        with_depth: dict[float, float] = {}
        if depth:
            depth_list = read_file_list(folder / "depth.txt")
            with_depth = dict(associate(list(rgb), list(depth_list), max_difference=max_difference))
            if not with_depth:
                raise ValueError(f"{folder}: no time stamp of rgb.txt has one of depth.txt within "
                                 f"{max_difference} s (TUM's association); nothing to pair")
        with_pose = dict(associate(list(with_depth) if depth else list(rgb), list(pose_at),
                                   max_difference=max_difference))
        if not with_pose:
            raise ValueError(f"{folder}: no colour frame has a ground-truth pose within {max_difference} s "
                             "(TUM's association)")
        frames = []
        for t in sorted(with_pose):
            entry = rgb[t]
            if not entry:
                raise ValueError(f"{folder / 'rgb.txt'}: time stamp {t} has no file name")
            depth_path = folder / depth_list[with_depth[t]][0] if depth else None
            frames.append(_Frame(folder / entry[0], depth_path, pose_at[with_pose[t]], t))
        values, source, dist = sequence_intrinsics(folder, intrinsics)
        return cls(folder, frames, values, source, dist)


def find_sequences(root: Path) -> list[Path]:
    """``root`` itself when it holds ``rgb.txt``, else its sub-folders that do (sorted)."""
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: TUM RGB-D folder not found")
    if (root / "rgb.txt").is_file():
        return [root]
    found = sorted(p for p in root.iterdir() if (p / "rgb.txt").is_file())
    if not found:
        raise ValueError(f"{root}: no TUM RGB-D sequence (a folder with rgb.txt, depth.txt and groundtruth.txt)")
    return found


class TUMRGBD(Dataset):
    """Clips of TUM RGB-D sequences: colour frames, the keyframe's depth, motion-capture poses.

    Args:
        root: a sequence folder, or a folder of sequence folders.
        frames: clip length N.
        size: model input ``(H, W)``; the frames (bilinear, averaging as Pillow does: the indoor
            model's band-limited training frames look so, and on SynthRoom's test clips rendered
            at 4x it beats plain bilinear sampling, 3-frame rotation 1.29 -> 1.15 degrees) and
            intrinsics are resized to it (None: native).
        stride: associated frames between consecutive clip frames (TUM runs at 30 Hz: 1 keeps the
            tiny motions, larger strides give a wider baseline).
        keyframe_step: use every k-th associated frame as a keyframe.
        intrinsics: ``(fx, fy, cx, cy)`` at the frames' size, ``"fr1"``/``"fr2"``/``"fr3"``/``"ros"``, or a
            file of four numbers; default: ``intrinsics.txt`` in the sequence, else the published values
            of the sensor the folder name says (``rgbd_dataset_freiburg1_xyz``: fr1). The published
            values are for 640 x 480 and are scaled to frames of another size.
        max_difference: association tolerance in seconds (TUM's default 0.02).
        max_depth: depths beyond this are set to 0 (no ground truth); the sensor's range is ~10 m.
        undistort: undistort the frames (bilinear) and the keyframe's depth (nearest neighbour) at
            their native size where the camera has a lens distortion (the published Freiburg 1
            and 2 calibration, or nine numbers in the intrinsics file); False keeps the frames as
            recorded and treats them as pinhole images.

    Each item is a :class:`~deepv2cd.data.Clip` whose ``meta`` holds ``dataset`` (``"tum-rgbd"``),
    ``sequence``, ``frame`` (index of the keyframe among the associated frames), ``frames``,
    ``timestamps``, ``eval_depth`` (native-resolution metres), ``intrinsics_source`` and
    ``undistorted`` (whether the frames were undistorted).

    Example:
        >>> data = TUMRGBD("rgbd_dataset_freiburg1_desk", frames=3, size=(96, 128), stride=5)  # doctest: +SKIP
        >>> clip = data[0]; clip.images.shape                                                # doctest: +SKIP
        torch.Size([3, 3, 96, 128])
    """

    def __init__(self, root: str | os.PathLike, frames: int = 3, size: tuple[int, int] | None = (96, 128),
                 stride: int = 1, keyframe_step: int = 1, intrinsics=None, max_difference: float = 0.02,
                 max_depth: float = 10.0, undistort: bool = True) -> None:
        if frames < 1 or stride < 1 or keyframe_step < 1:
            raise ValueError(f"frames, stride, keyframe_step: expected >= 1, got {frames}, {stride}, {keyframe_step}")
        if size is not None and (len(size) != 2 or min(size) <= 0):
            raise ValueError(f"size: expected a positive (height, width), got {size}")
        if not isinstance(undistort, bool):
            raise ValueError(f"undistort: expected true or false, got {undistort!r}")
        self.frames, self.stride, self.size, self.max_depth = int(frames), int(stride), size, float(max_depth)
        self.undistort = undistort
        # (sequence folder, native size) -> the undistorted frames' intrinsics and the grid that makes them
        self._lenses: dict = {}
        self.sequences = [TUMSequence.read(p, intrinsics, max_difference) for p in find_sequences(Path(root))]
        self.samples = [(s, k) for s, seq in enumerate(self.sequences) for k in range(0, len(seq.frames),
                                                                                      keyframe_step)]

    def __len__(self) -> int:
        return len(self.samples)

    def sequence_frames(self, index: int, max_frames: int | None = None) -> dict:
        """Sequence ``index`` as one stream for trajectory evaluation, every ``stride``-th associated frame.

        Returns:
            ``{"name", "images" [T, 3, H, W], "intrinsics" [4], "poses" [T, 4, 4] world-to-camera
            (world = first frame), "timestamps" [T]}`` at the data set's ``size``.
        """
        seq = self.sequences[index]
        chosen = seq.frames[::self.stride][:max_frames]
        images = [read_rgb(f.rgb) for f in chosen]
        native = tuple(images[0].shape[-2:])
        size = tuple(self.size) if self.size is not None else native
        g = np.stack([f.pose for f in chosen])
        images = self._pinhole(seq, torch.stack(images), native)
        return {"name": seq.folder.name, "images": resize_antialiased(images, size),
                "intrinsics": self._intrinsics(seq, native, size),
                "poses": torch.from_numpy(g @ np.linalg.inv(g[0])), "timestamps": [f.time for f in chosen]}

    def _native_intrinsics(self, seq: TUMSequence, native: tuple[int, int]) -> torch.Tensor:
        """The recorded frames' ``(fx, fy, cx, cy)`` at their native size (float64)."""
        K = torch.from_numpy(seq.intrinsics)
        if seq.intrinsics_source.startswith("published"):
            K = resize_intrinsics(K, TUM_SIZE, native)  # the published values are for 640 x 480 frames
        return K

    def _lens(self, seq: TUMSequence, native: tuple[int, int]):
        """``(intrinsics, grid)`` of the undistorted frames at the native size, made once per sequence:
        the least zoom that leaves no pixel empty, and the undistortion grid into it."""
        key = (seq.folder, native)
        if key not in self._lenses:
            self._lenses[key] = pinhole_lens(native, self._native_intrinsics(seq, native), seq.distortion)
        return self._lenses[key]

    def _pinhole_intrinsics(self, seq: TUMSequence, native: tuple[int, int]) -> torch.Tensor:
        """The intrinsics of the frames as the clips hold them, at the native size: the recorded
        ones, or those of the undistorted frames."""
        return self._lens(seq, native)[0] if self._undistorts(seq) else self._native_intrinsics(seq, native)

    def _intrinsics(self, seq: TUMSequence, native: tuple[int, int], size: tuple[int, int]) -> torch.Tensor:
        return resize_intrinsics(self._pinhole_intrinsics(seq, native), native, size).float()

    def _undistorts(self, seq: TUMSequence) -> bool:
        return self.undistort and has_distortion(seq.distortion)

    def _pinhole(self, seq: TUMSequence, x: torch.Tensor, native: tuple[int, int], mode: str = "bilinear"):
        """Frames ``[T, 3, H, W]`` (or a depth map ``[1, H, W]``, ``mode="nearest"``) undistorted at
        their native size where the camera distorts, as they are otherwise."""
        if not self._undistorts(seq):
            return x
        return resample(x, self._lens(seq, native)[1], mode)

    def _window(self, k: int, length: int) -> list[int]:
        return [min(max(k + o * self.stride, 0), length - 1) for o in window_offsets(self.frames)]

    def __getitem__(self, index: int) -> Clip:
        s, k = self.samples[index]
        seq = self.sequences[s]
        window = self._window(k, len(seq.frames))
        frames = [seq.frames[j] for j in window]
        images = [read_rgb(f.rgb) for f in frames]
        native = tuple(images[0].shape[-2:])
        for f, image in zip(frames, images):
            if tuple(image.shape[-2:]) != native:
                raise ValueError(f"{f.rgb}: size {image.shape[-1]}x{image.shape[-2]} differs from the keyframe's "
                                 f"{native[1]}x{native[0]}")
        eval_depth = torch.from_numpy(read_tum_depth(frames[0].depth, native))
        eval_depth = self._pinhole(seq, eval_depth[None], native, mode="nearest")[0]
        eval_depth[eval_depth > self.max_depth] = 0.0
        size = tuple(self.size) if self.size is not None else native
        # as the band-limited training renders
        images_t = resize_antialiased(self._pinhole(seq, torch.stack(images), native), size)
        intrinsics = self._intrinsics(seq, native, size)
        g = np.stack([f.pose for f in frames])
        poses = torch.from_numpy(g @ np.linalg.inv(g[0])).float()
        meta = {
            "dataset": "tum-rgbd", "sequence": seq.folder.name, "frame": k, "frames": window,
            "timestamps": [f.time for f in frames], "native_size": native, "eval_depth": eval_depth,
            "intrinsics_source": seq.intrinsics_source, "undistorted": self._undistorts(seq), "poses_valid": True,
        }
        return Clip(images=images_t, intrinsics=intrinsics, poses=poses, depth=resize_nearest(eval_depth, size),
                    meta=meta)
