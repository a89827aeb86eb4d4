"""Reading the real data sets' image files, and the two resamplings their protocols use.

- Colour images are resized bilinearly without antialiasing, which is what ``cv2.resize`` (the
  published loaders' call) does, with pixel centres at half-integers of the edge coordinates.
- Sparse or label maps (lidar depth, annotated depth, object masks) are resampled by nearest
  neighbour, so that a 0 ("no ground truth") is never blended into a valid value.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image


def _open(path: str | os.PathLike) -> Image.Image:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: image file not found")
    try:
        image = Image.open(path)
        image.load()
    except OSError as exc:
        raise ValueError(f"{path}: unreadable image ({exc})") from exc
    return image


def read_rgb(path: str | os.PathLike) -> torch.Tensor:
    """An 8-bit colour image as a ``[3, H, W]`` float32 tensor in [0, 255] (RGB order).

    Example:
        >>> read_rgb("image_02/data/0000000000.png").shape     # doctest: +SKIP
        torch.Size([3, 375, 1242])
    """
    array = np.asarray(_open(path).convert("RGB"), dtype=np.uint8)
    return torch.from_numpy(array.copy()).permute(2, 0, 1).float()


def read_png_uint16(path: str | os.PathLike) -> np.ndarray:
    """A 16-bit single-channel PNG (KITTI depth, disparity) as an ``[H, W]`` uint16 array.

    Raises:
        ValueError: the file is not a 16-bit single-channel image.
    """
    image = _open(path)
    if image.mode not in ("I;16", "I;16B", "I"):
        raise ValueError(f"{path}: expected a 16-bit single-channel PNG, got mode {image.mode}")
    array = np.asarray(image)
    if array.ndim != 2 or array.min() < 0 or array.max() > 65535:
        raise ValueError(f"{path}: expected a 16-bit single-channel PNG")
    return array.astype(np.uint16)


def read_png_labels(path: str | os.PathLike) -> np.ndarray:
    """A single-channel 8- or 16-bit label PNG (KITTI 2015 ``obj_map``) as an ``[H, W]`` int32 array."""
    image = _open(path)
    if image.mode in ("RGB", "RGBA", "P"):
        raise ValueError(f"{path}: expected a single-channel label image, got mode {image.mode}")
    return np.asarray(image).astype(np.int32)


def resize_bilinear(image: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Bilinear resize of ``[C, H, W]`` (or ``[B, C, H, W]``) to ``size = (H', W')``, as ``cv2.resize`` does.

    No antialiasing, ``align_corners=False``: a pixel ``x'`` samples the source at
    ``(x' + 0.5) * W / W' - 0.5``, the convention of ``deepv2cd.geometry.scale_intrinsics``.
    """
    return _bilinear(image, size, antialias=False)


def resize_antialiased(image: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Bilinear resize of ``[C, H, W]`` (or ``[B, C, H, W]``) that averages when shrinking, as Pillow's
    ``Image.BILINEAR`` does (``torch``'s ``antialias=True``), same pixel convention as :func:`resize_bilinear`.

    For frames several times larger than the model's input (TUM's 640 x 480 to 128 x 96) plain
    bilinear sampling aliases fine texture into noise that differs from frame to frame; the
    synthetic training frames are rendered band-limited, so an averaging resize is what they look like.
    """
    return _bilinear(image, size, antialias=True)


def _bilinear(image: torch.Tensor, size: tuple[int, int], antialias: bool) -> torch.Tensor:
    if tuple(image.shape[-2:]) == tuple(size):
        return image
    batched = image.dim() == 4
    x = image if batched else image[None]
    out = F.interpolate(x.float(), size=tuple(size), mode="bilinear", align_corners=False, antialias=antialias)
    return out if batched else out[0]


def resize_nearest(values: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Nearest-neighbour resize of an ``[H, W]`` map to ``size``; every output value is an input value.

    A pixel ``x'`` takes the source pixel whose centre is nearest to ``(x' + 0.5) * W / W' - 0.5``,
    so zeros (no ground truth) stay zeros and are never averaged into valid depths.
    """
    if tuple(values.shape[-2:]) == tuple(size):
        return values
    dtype = values.dtype
    x = values[None, None].to(torch.float64)
    out = F.interpolate(x, size=tuple(size), mode="nearest-exact")[0, 0]
    return out.to(dtype)


def read_png_scaled(path: str | os.PathLike, divisor: float = 256.0) -> np.ndarray:
    """A KITTI-style 16-bit PNG as float32 ``value / divisor``; 0 stays 0 ("no ground truth").

    KITTI's annotated depth maps and KITTI 2015 disparities store ``round(x * 256)``.
    """
    return (read_png_uint16(path).astype(np.float32) / np.float32(divisor)).astype(np.float32)
