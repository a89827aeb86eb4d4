"""Turn what a user passes to ``predict`` into the tensors the networks take, with clear errors.

Images may be torch tensors, numpy arrays or a list of per-frame arrays, uint8 or float in
[0, 255], shaped ``[B, N, 3, H, W]``, ``[N, 3, H, W]`` or channels-last ``[N, H, W, 3]`` (and
``[B, N, H, W, 3]``). Intrinsics are ``[4]`` or ``[B, 4]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from .._checks import check_intrinsics


def _to_tensor(name: str, value: Any) -> torch.Tensor:
    if isinstance(value, torch.Tensor):
        return value
    if isinstance(value, np.ndarray):
        if value.dtype == object:
            raise ValueError(f"{name}: expected a numeric array, got dtype object")
        return torch.from_numpy(np.ascontiguousarray(value))
    raise ValueError(f"{name}: expected a torch.Tensor or numpy array, got {type(value).__name__}")


def _as_float(name: str, t: torch.Tensor) -> torch.Tensor:
    if t.dtype == torch.bool or t.is_complex():
        raise ValueError(f"{name}: expected uint8 or float values in [0, 255], got dtype {t.dtype}")
    return t.to(torch.float32)


def as_clip_images(images: Any) -> torch.Tensor:
    """Images in any accepted layout -> ``[B, N, 3, H, W]`` float32 in [0, 255].

    Example:
        >>> as_clip_images(np.zeros((4, 8, 12, 3), dtype=np.uint8)).shape
        torch.Size([1, 4, 3, 8, 12])
    """
    if isinstance(images, Sequence) and not isinstance(images, (str, bytes)):
        frames = [_to_tensor(f"images[{i}]", f) for i, f in enumerate(images)]
        if not frames:
            raise ValueError("images: got an empty list of frames")
        shapes = {tuple(f.shape) for f in frames}
        if len(shapes) > 1:
            raise ValueError(f"images: all frames must have the same size, got shapes {sorted(shapes)}")
        if frames[0].dim() != 3:
            raise ValueError(f"images: a list holds frames [3, H, W] or [H, W, 3], got {list(frames[0].shape)}")
        t = torch.stack(frames)
    else:
        t = _to_tensor("images", images)
    t = _as_float("images", t)
    if t.dim() == 4:
        t = t[None]
    if t.dim() != 5:
        raise ValueError(
            f"images: expected [B, N, 3, H, W], [N, 3, H, W] or [N, H, W, 3], got shape {list(t.shape)}"
        )
    if t.shape[2] != 3:
        if t.shape[-1] != 3:
            raise ValueError(f"images: expected 3 colour channels (dim 2 or last), got shape {list(t.shape)}")
        t = t.permute(0, 1, 4, 2, 3)
    if t.shape[1] < 2:
        raise ValueError(f"images: a clip needs at least 2 frames, got {t.shape[1]}")
    if t.shape[-2] < 1 or t.shape[-1] < 1:
        raise ValueError(f"images: empty frames, shape {list(t.shape)}")
    return t.contiguous()


def as_intrinsics(intrinsics: Any, batch: int) -> torch.Tensor:
    """``[4]`` or ``[B, 4]`` (tensor, array or list) -> ``[B, 4]`` float32, checked.

    Example:
        >>> as_intrinsics([100.0, 100.0, 63.5, 31.5], batch=2).shape
        torch.Size([2, 4])
    """
    if isinstance(intrinsics, (list, tuple)):
        intrinsics = np.asarray(intrinsics, dtype=np.float64)
    K = _as_float("intrinsics", _to_tensor("intrinsics", intrinsics))
    if K.dim() == 1:
        K = K[None]
    if K.dim() != 2 or K.shape[1] != 4 or K.shape[0] not in (1, batch):
        raise ValueError(f"intrinsics: expected [4] or [{batch}, 4] = [fx, fy, cx, cy], got shape {list(K.shape)}")
    check_intrinsics("intrinsics", K)
    return K.expand(batch, 4).contiguous()
