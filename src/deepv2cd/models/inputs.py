"""Turn what a user passes to ``predict`` into the tensors the networks take, with clear errors.

Images may be torch tensors, numpy arrays or a list of per-frame arrays, uint8 or float in
[0, 255], shaped ``[B, N, 3, H, W]``, ``[N, 3, H, W]`` or channels-last ``[N, H, W, 3]`` (and
``[B, N, H, W, 3]``). Intrinsics are ``[4]`` or ``[B, 4]``; known poses ``[N, 4, 4]`` or
``[B, N, 4, 4]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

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


def as_poses(poses: Any, batch: int, frames: int) -> torch.Tensor:
    """Known world-to-camera poses ``[N, 4, 4]`` or ``[B, N, 4, 4]`` -> ``[B, N, 4, 4]`` float64, checked.

    Each must be a rigid motion: finite, last row ``0 0 0 1``, a rotation block with ``R R^T = I``
    and ``det R = 1`` to within 1e-3 (poses written with six or more digits pass).

    Example:
        >>> as_poses(torch.eye(4).expand(3, 4, 4), batch=1, frames=3).shape
        torch.Size([1, 3, 4, 4])
    """
    if isinstance(poses, (list, tuple)):
        poses = np.asarray(poses, dtype=np.float64)
    T = _as_float("poses", _to_tensor("poses", poses)).double()
    if T.dim() == 3:
        T = T[None]
    if T.dim() != 4 or T.shape[1:] != (frames, 4, 4) or T.shape[0] not in (1, batch):
        raise ValueError(f"poses: expected [{frames}, 4, 4] or [{batch}, {frames}, 4, 4] world-to-camera poses "
                         f"(one per frame), got shape {list(T.shape)}")
    if not torch.isfinite(T).all():
        raise ValueError("poses: expected finite values")
    R = T[..., :3, :3]
    eye = torch.eye(3, dtype=T.dtype)
    bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=T.dtype)
    if ((R @ R.transpose(-1, -2) - eye).abs().amax() > 1e-3 or (torch.linalg.det(R) - 1).abs().amax() > 1e-3
            or (T[..., 3, :] - bottom).abs().amax() > 1e-6):
        raise ValueError("poses: expected rigid motions (a rotation block and a last row 0 0 0 1)")
    return T.expand(batch, frames, 4, 4).contiguous()


def resize_clip(clip: torch.Tensor, size: tuple[int, int], to: tuple[int, int]) -> torch.Tensor:
    """``[B, N, 3, *size]`` -> ``[B, N, 3, *to]``, bilinear and antialiased, in [0, 255]."""
    B, N = clip.shape[:2]
    if tuple(size) == tuple(to):
        return clip
    return F.interpolate(clip.flatten(0, 1), size=to, mode="bilinear", align_corners=False,
                         antialias=True).view(B, N, 3, *to).clamp(0, 255)


def resize_maps(x: torch.Tensor | None, to: tuple[int, int]) -> torch.Tensor | None:
    """``[B, h, w]`` -> ``[B, *to]``, bilinear (None and maps of that size as they are)."""
    if x is None or tuple(x.shape[-2:]) == tuple(to):
        return x
    return F.interpolate(x[:, None], size=to, mode="bilinear", align_corners=False)[:, 0]


def check_predict_options(frames: int, keyframe, iterations, mode, refine_poses, pose_source) -> None:
    """One clear ``ValueError`` for a bad option of :meth:`DeepV2cD.predict` (``frames``: N)."""
    if isinstance(keyframe, bool) or not isinstance(keyframe, int) or not 0 <= keyframe < frames:
        raise ValueError(f"keyframe: expected a frame index in [0, {frames}), got {keyframe!r}")
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
        raise ValueError(f"iterations: expected a positive integer, got {iterations!r}")
    if mode not in ("keyframe", "global"):
        raise ValueError(f"mode: expected 'keyframe' or 'global', got {mode!r}")
    if refine_poses is not None and not isinstance(refine_poses, bool):
        raise ValueError(f"refine_poses: expected True, False or None, got {refine_poses!r}")
    if pose_source not in ("five-point", "network"):
        raise ValueError(f"pose_source: expected 'five-point' or 'network', got {pose_source!r}")
