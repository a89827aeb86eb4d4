"""``ImageFolder``: a user's own frames (a folder of images or a video file) and their intrinsics.

A folder is read in file-name order (``000.png``, ``001.png``, ...; any of PNG, JPEG, BMP, TIFF,
WebP); a video (mp4, mov, avi, mkv, webm, m4v) frame by frame through imageio's ffmpeg plugin.

Intrinsics ``[fx, fy, cx, cy]`` in pixels of the original frames, first found of:

1. the ``intrinsics`` argument: four numbers, a ``"fx,fy,cx,cy"`` string or a path to a file;
2. ``intrinsics.txt`` in the folder (for a video: ``<video stem>.intrinsics.txt`` or
   ``intrinsics.txt`` beside it): four numbers separated by spaces, commas or new lines
   (DeepV2D's demo format, one a line), or the nine numbers of a 3x3 camera matrix;
3. a guess, with a warning: ``fx = fy = 1.2 W`` (a horizontal field of view of about 45 degrees,
   typical of phone and dash cameras), ``cx = (W - 1) / 2``, ``cy = (H - 1) / 2``.

With ``size=(H, W)`` every frame is resized to that size and the intrinsics are scaled with it
(``f' = s f``, ``c' = s (c + 0.5) - 0.5``).
"""

from __future__ import annotations

import os
import re
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from ..geometry import crop_intrinsics, resize_intrinsics
from ..geometry.distortion import UndistortionGrid, has_distortion, pinhole_lens, resample
from .clip import Clip

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v")
GUESS_FOCAL_FACTOR = 1.2


def _natural_key(name: str):
    # "frame2.png" before "frame10.png": digit runs compare as numbers, the rest as text.
    return [(0, int(part), "") if part.isdigit() else (1, 0, part) for part in re.split(r"(\d+)", name)]


# aspect ratios (W / H) further apart than this factor are worth a warning
ASPECT_TOLERANCE = 1.15


def centre_crop_box(size: tuple[int, int], target: tuple[int, int]) -> tuple[int, int, int, int]:
    """``(top, left, height, width)`` of the largest centred crop of ``size`` with ``target``'s aspect.

    Example:
        >>> centre_crop_box((480, 640), (192, 1088))   # 4:3 frames, a 17:3 model
        (183, 0, 113, 640)
    """
    h0, w0 = size
    aspect = target[1] / target[0]
    if w0 / h0 > aspect:  # too wide: keep the full height
        w = max(1, round(h0 * aspect))
        return 0, (w0 - w) // 2, h0, w
    h = max(1, round(w0 / aspect))
    return (h0 - h) // 2, 0, h, w0


def _tokens(text: str) -> list[str]:
    """The numbers of a small text file: ``#`` starts a comment; spaces, commas, semicolons separate."""
    lines = [line.split("#", 1)[0] for line in text.splitlines()]
    return [t for t in re.split(r"[\s,;]+", " ".join(lines)) if t]


def parse_intrinsics(text: str, source: str) -> list[float]:
    """Four numbers ``fx, fy, cx, cy`` from text (or a 3x3 camera matrix); ``source`` names it in errors.

    Lines starting with ``#`` are comments; numbers may be separated by spaces, commas or new lines.

    Example:
        >>> parse_intrinsics("500 500\\n319.5 239.5", "intrinsics.txt")
        [500.0, 500.0, 319.5, 239.5]
    """
    tokens = _tokens(text)
    try:
        values = [float(t) for t in tokens]
    except ValueError:
        raise ValueError(f"{source}: malformed intrinsics, expected four numbers fx fy cx cy, "
                         f"got {' '.join(tokens)[:80]!r}") from None
    if len(values) == 9:
        K = np.array(values).reshape(3, 3)
        if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[0, 1] != 0 or K[1, 0] != 0:
            raise ValueError(f"{source}: a 3x3 camera matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], "
                             f"got {values}")
        values = [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]
    if len(values) != 4:
        raise ValueError(f"{source}: malformed intrinsics, expected four numbers fx fy cx cy, got {len(values)}")
    if not all(np.isfinite(values)) or values[0] <= 0 or values[1] <= 0:
        raise ValueError(f"{source}: malformed intrinsics, fx and fy must be finite and positive, got {values}")
    return [float(v) for v in values]


def parse_distortion(text: str, source: str) -> list[float]:
    """Lens distortion ``k1, k2, p1, p2[, k3]`` (OpenCV's order) from text; ``source`` names it in errors.

    Example:
        >>> parse_distortion("-0.28, 0.07, 0, 0", "distortion.txt")
        [-0.28, 0.07, 0.0, 0.0]
    """
    tokens = _tokens(text)
    try:
        values = [float(t) for t in tokens]
    except ValueError:
        values = []
    if len(values) not in (4, 5) or not all(np.isfinite(values)):
        raise ValueError(f"{source}: malformed distortion, expected four or five numbers k1 k2 p1 p2 [k3] "
                         f"(OpenCV's order), got {' '.join(tokens)[:80]!r}")
    return values


def guess_intrinsics(height: int, width: int) -> list[float]:
    """The documented guess for an unknown camera: ``fx = fy = 1.2 W``, principal point at the centre."""
    f = GUESS_FOCAL_FACTOR * width
    return [f, f, (width - 1) / 2.0, (height - 1) / 2.0]


def _read_image(path: Path) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise ValueError(f"{path}: unreadable image ({exc.__class__.__name__}: {exc})"[:300]) from None


def _resize(frame: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    from PIL import Image

    if frame.shape[:2] == tuple(size):
        return frame
    # Bilinear with Pillow's area-aware support: antialiased when shrinking.
    return np.asarray(Image.fromarray(frame).resize((size[1], size[0]), Image.BILINEAR), dtype=np.uint8)


class ImageFolder:
    """Frames of one monocular camera from a folder of images or a video file, in time order.

    Args:
        path: a folder of frames (sorted by file name) or a video file.
        intrinsics: ``[fx, fy, cx, cy]`` in pixels of the original frames: four numbers, a tensor, a
            ``"fx,fy,cx,cy"`` string or a path to a text file. None: ``intrinsics.txt`` or a guess.
        keyframe: index of the keyframe (default: the first file of a folder, as in DeepV2D's demo
            clips; the middle frame of a video). Negative values count from the end.
        size: ``(H, W)`` to resize every frame to (intrinsics follow); None keeps the frames' size.
        step: keep every ``step``-th frame (a 30 fps video moves little between frames).
        max_frames: keep at most this many frames (after ``step``).
        crop: centre-crop to ``size``'s aspect ratio before resizing, instead of stretching.
        distortion: the lens distortion ``k1, k2, p1, p2[, k3]`` of the camera (OpenCV's model, for
            ``intrinsics``): numbers, a ``"k1,k2,p1,p2"`` string or a text file. None:
            ``distortion.txt`` beside the intrinsics file (or the folder's, or the video's
            ``<name>.distortion.txt``) when there is one, else a pinhole camera. Each frame is then
            undistorted at its original size, before any crop or resize, into the pinhole camera of
            the same principal point and the widest view whose every pixel is seen
            (:func:`deepv2cd.geometry.distortion.inner_intrinsics`); :attr:`intrinsics` are that
            camera's.

    Attributes:
        frames: ``[T, H, W, 3]`` uint8 numpy array.
        intrinsics: ``[4]`` float32 tensor, in pixels of ``frames``.
        intrinsics_source: ``"argument"``, the intrinsics file's path, or ``"guess"``.
        distortion: the coefficients undistorted (a list) or None (a pinhole camera).
        names: ``T`` frame names (file names, or ``frame_000123`` for a video).
        fps: frames per second of a video after ``step`` (None for a folder).
        original_size: ``(H, W)`` before resizing.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: no frames or a single frame, frames of different sizes, an unreadable file or
            video, malformed intrinsics. The message names the file.

    Example:
        >>> folder = ImageFolder("my_frames/", size=(192, 1088))            # doctest: +SKIP
        >>> clip = folder.clip()    # Clip: images [T, 3, 192, 1088], keyframe first  # doctest: +SKIP
    """

    def __init__(self, path: str | os.PathLike, intrinsics=None, keyframe: int | None = None,
                 size: tuple[int, int] | None = None, step: int = 1, max_frames: int | None = None,
                 crop: bool = False, distortion=None) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"{self.path}: no such folder or video file")
        if step < 1:
            raise ValueError(f"step: expected a positive integer, got {step}")
        if max_frames is not None and max_frames < 1:
            raise ValueError(f"max_frames: expected a positive integer, got {max_frames}")
        if size is not None and (len(size) != 2 or min(size) <= 0):
            raise ValueError(f"size: expected (H, W) with positive sizes, got {size}")
        self.is_video = self.path.is_file()
        size = None if size is None else (int(size[0]), int(size[1]))
        # Frames are resized as they are read, so a long video never holds its full-size frames at once.
        self._size = size
        self._crop = bool(crop) and size is not None
        self.crop_box: tuple[int, int, int, int] | None = None  # (top, left, height, width) of the crop
        self.original_size: tuple[int, int] = (0, 0)
        self.step = step
        self.source_frames: int | None = None  # a folder's image files (a video's count is not known)
        self._intrinsics_arg, self._distortion_arg = intrinsics, distortion
        self._lens: tuple | None = None  # (pinhole intrinsics, undistortion grid) once the first frame is read
        if self.is_video:
            frames, self.names, self.fps = self._read_video(step, max_frames)
        else:
            frames, self.names = self._read_folder(step, max_frames)
            self.fps = None
        h0, w0 = self.original_size
        K = self._lens[0].float()
        if self.crop_box is not None:
            top, left, h0, w0 = self.crop_box
            K = crop_intrinsics(K, top, left)
        if size is not None:
            K = resize_intrinsics(K, (h0, w0), size)
            self._warn_aspect(size)
        self.frames = np.stack(frames)
        self.intrinsics = K
        n = len(self.names)
        default = n // 2 if self.is_video else 0
        k = default if keyframe is None else int(keyframe)
        if not -n <= k < n:
            raise ValueError(f"keyframe: expected an index in [0, {n - 1}], got {keyframe}")
        self.keyframe = k % n

    # --- reading ----------------------------------------------------------------------------------

    def _keep(self, frame: np.ndarray) -> np.ndarray:
        if self.original_size == (0, 0):
            self.original_size = (frame.shape[0], frame.shape[1])
            if self._crop:
                self.crop_box = centre_crop_box(self.original_size, self._size)
            self._lens = self._find_lens(*self.original_size)
        if self._lens[1] is not None:  # undistorted at the original size, before any crop or resize
            x = resample(torch.from_numpy(frame).permute(2, 0, 1), self._lens[1])
            frame = x.permute(1, 2, 0).round().clamp(0, 255).to(torch.uint8).numpy()
        if self.crop_box is not None:
            top, left, h, w = self.crop_box
            frame = frame[top:top + h, left:left + w]
        return frame if self._size is None else _resize(frame, self._size)

    def _warn_aspect(self, size: tuple[int, int]) -> None:
        """Say when the frames' aspect ratio differs from the model's by more than 15 %, and what is done."""
        h0, w0 = self.original_size
        ratio = (w0 / h0) / (size[1] / size[0])
        if abs(np.log(ratio)) <= np.log(ASPECT_TOLERANCE):
            return
        what = (f"cropped to the centre {self.crop_box[3]}x{self.crop_box[2]} first (--crop)" if self.crop_box
                else "stretched to it; --crop takes the centre of each frame instead")
        warnings.warn(f"{self.path}: frames are {w0}x{h0} (aspect {w0 / h0:.2f}) and read at "
                      f"{size[1]}x{size[0]} (the model's aspect {size[1] / size[0]:.2f}): {what}", UserWarning,
                      stacklevel=3)

    def _read_folder(self, step: int, max_frames: int | None) -> tuple[list[np.ndarray], list[str]]:
        files = sorted((p for p in self.path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
                        and not p.name.startswith(".")), key=lambda p: _natural_key(p.name))
        self.source_frames = len(files)  # before step and max_frames: frame i is file i * step
        files = files[::step][:max_frames]
        if not files:
            raise ValueError(f"{self.path}: no image files ({', '.join(IMAGE_SUFFIXES)}) in this folder")
        if len(files) == 1:
            raise ValueError(f"{self.path}: only one frame ({files[0].name}); depth from motion needs at least 2")
        frames: list[np.ndarray] = []
        for f in files:
            img = _read_image(f)
            h0, w0 = self.original_size
            if frames and img.shape[:2] != (h0, w0):
                raise ValueError(f"{f}: frame size {img.shape[1]}x{img.shape[0]} differs from "
                                 f"{files[0].name}'s {w0}x{h0} (W x H)")
            frames.append(self._keep(img))
        return frames, [f.name for f in files]

    def _read_video(self, step: int, max_frames: int | None):
        if self.path.suffix.lower() not in VIDEO_SUFFIXES:
            raise ValueError(f"{self.path}: not a folder nor a video file ({', '.join(VIDEO_SUFFIXES)})")
        try:
            import imageio.v3 as iio
        except ImportError:  # pragma: no cover - imageio is a dependency
            raise ValueError(f"{self.path}: reading video needs imageio with imageio-ffmpeg") from None
        frames: list[np.ndarray] = []
        names: list[str] = []
        fps = None
        try:
            meta = iio.immeta(self.path, plugin="FFMPEG")
            fps = meta.get("fps")
            for i, frame in enumerate(iio.imiter(self.path, plugin="FFMPEG")):
                if i % step:
                    continue
                frames.append(self._keep(np.ascontiguousarray(frame[..., :3], dtype=np.uint8)))
                names.append(f"frame_{i:06d}")
                if max_frames is not None and len(frames) >= max_frames:
                    break
        except (OSError, RuntimeError, ValueError, StopIteration) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else exc.__class__.__name__
            if not frames:  # the reader's own first line, whole: it says what it found in the file
                raise ValueError(f"{self.path}: not a readable video ({first})") from None
            # A truncated recording: keep the frames decoded so far, and say so.
            warnings.warn(f"{self.path}: the video could not be read past frame {len(frames) * step - 1} "
                          f"({first[:120]}); using the {len(frames)} frames before", UserWarning, stacklevel=3)
        if not frames:
            raise ValueError(f"{self.path}: the video has no frames")
        if len(frames) == 1:
            raise ValueError(f"{self.path}: the video has a single frame; depth from motion needs at least 2")
        fps = float(fps) / step if fps and np.isfinite(fps) and fps > 0 else None
        return frames, names, fps

    def _find_lens(self, height: int, width: int) -> tuple[torch.Tensor, UndistortionGrid | None]:
        """The frames' intrinsics (float64) and, for a distorting lens, the grid that undistorts them."""
        K, self.intrinsics_source = self._find_intrinsics(self._intrinsics_arg, height, width)
        dist = self._find_distortion(self._distortion_arg)
        K = torch.tensor(K, dtype=torch.float64)
        self.distortion = dist if has_distortion(dist) else None
        if self.distortion is None:
            return K, None
        return pinhole_lens((height, width), K, dist)

    def _find_distortion(self, distortion) -> list[float] | None:
        if distortion is not None:
            if isinstance(distortion, (str, os.PathLike)) and Path(distortion).is_file():
                return parse_distortion(Path(distortion).read_text(errors="replace"), str(distortion))
            if isinstance(distortion, os.PathLike) or (isinstance(distortion, str) and distortion.endswith(".txt")):
                raise FileNotFoundError(f"{distortion}: no such distortion file")
            if isinstance(distortion, str):
                return parse_distortion(distortion, "distortion")
            values = distortion.tolist() if hasattr(distortion, "tolist") else list(distortion)
            return parse_distortion(" ".join(str(float(v)) for v in values), "distortion")
        if self.intrinsics_source == "guess":
            return None  # no calibration at all: no lens model either
        beside = Path(self.intrinsics_source).with_name("distortion.txt") if self.intrinsics_source != "argument" \
            else None
        own = self.path.with_name(self.path.stem + ".distortion.txt") if self.is_video else self.path / "distortion.txt"
        for c in (beside, own):
            if c is not None and c.is_file():
                return parse_distortion(c.read_text(errors="replace"), str(c))
        return None

    def _find_intrinsics(self, intrinsics, height: int, width: int) -> tuple[list[float], str]:
        if intrinsics is not None:
            if isinstance(intrinsics, (str, os.PathLike)) and Path(intrinsics).is_file():
                return parse_intrinsics(Path(intrinsics).read_text(errors="replace"), str(intrinsics)), \
                    str(intrinsics)
            if isinstance(intrinsics, os.PathLike) or (
                    isinstance(intrinsics, str) and (intrinsics.lower().endswith(".txt") or os.sep in intrinsics)):
                raise FileNotFoundError(f"{intrinsics}: no such intrinsics file")
            if isinstance(intrinsics, str):
                return parse_intrinsics(intrinsics, "intrinsics"), "argument"
            try:
                values = intrinsics.tolist() if hasattr(intrinsics, "tolist") else list(intrinsics)
            except TypeError:
                values = intrinsics
            if not isinstance(values, Sequence) or len(values) != 4:
                raise ValueError(f"intrinsics: expected four numbers fx, fy, cx, cy, got {values}")
            return parse_intrinsics(" ".join(str(float(v)) for v in values), "intrinsics"), "argument"
        if self.is_video:
            candidates = [self.path.with_name(self.path.stem + ".intrinsics.txt"),
                          self.path.with_name("intrinsics.txt")]
        else:
            candidates = [self.path / "intrinsics.txt"]
        for c in candidates:
            if c.is_file():
                return parse_intrinsics(c.read_text(errors="replace"), str(c)), str(c)
        guess = guess_intrinsics(height, width)
        warnings.warn(
            f"{self.path}: no intrinsics given and no {candidates[0].name} found; guessing fx = fy = "
            f"{GUESS_FOCAL_FACTOR} W = {guess[0]:.1f}, cx = {guess[2]:.1f}, cy = {guess[3]:.1f} "
            "(pass --intrinsics fx,fy,cx,cy for metric results)", UserWarning, stacklevel=6)  # the caller's line
        return guess, "guess"

    # --- access -----------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.names)

    def __getitem__(self, index: int) -> torch.Tensor:
        """Frame ``index`` as ``[3, H, W]`` float32 in [0, 255]."""
        return torch.from_numpy(self.frames[index]).permute(2, 0, 1).float()

    @property
    def size(self) -> tuple[int, int]:
        """``(H, W)`` of the frames as served."""
        return self.frames.shape[1], self.frames.shape[2]

    def images(self, indices: Sequence[int] | None = None) -> torch.Tensor:
        """Frames ``indices`` (default all) in the given order: ``[n, 3, H, W]`` float32 in [0, 255]."""
        idx = list(range(len(self))) if indices is None else list(indices)
        return torch.from_numpy(self.frames[idx]).permute(0, 3, 1, 2).float()

    def clip(self, indices: Sequence[int] | None = None, keyframe: int | None = None) -> Clip:
        """A :class:`Clip` of frames ``indices`` (default all), reordered keyframe first.

        Args:
            indices: frame indices in time order.
            keyframe: a frame index among ``indices`` (default: :attr:`keyframe` when it is among
                them, else the middle one).

        Returns:
            Clip with identity poses and no depth (all zeros); ``meta`` holds ``frame_indices`` (in
            the clip's order), ``names``, ``source`` and ``intrinsics_source``.
        """
        idx = list(range(len(self))) if indices is None else [int(i) for i in indices]
        if len(idx) < 2:
            raise ValueError(f"indices: a clip needs at least 2 frames, got {len(idx)}")
        if keyframe is None:
            keyframe = self.keyframe if self.keyframe in idx else idx[len(idx) // 2]
        if keyframe not in idx:
            raise ValueError(f"keyframe: frame {keyframe} is not among the clip's frames {idx}")
        order = [keyframe] + [i for i in idx if i != keyframe]
        h, w = self.size
        return Clip(
            images=self.images(order),
            intrinsics=self.intrinsics.clone(),
            poses=torch.eye(4).repeat(len(order), 1, 1),
            depth=torch.zeros(h, w),
            meta={"dataset": "folder", "source": str(self.path), "frame_indices": order,
                  "names": [self.names[i] for i in order], "intrinsics_source": self.intrinsics_source,
                  "distortion": self.distortion},
        )

    def __repr__(self) -> str:
        kind = "video" if self.is_video else "folder"
        return (f"ImageFolder({str(self.path)!r}, {kind}, frames={len(self)}, size={self.size}, "
                f"keyframe={self.keyframe}, intrinsics={[round(v, 2) for v in self.intrinsics.tolist()]} "
                f"from {self.intrinsics_source})")
