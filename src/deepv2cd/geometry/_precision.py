"""Geometry never runs under reduced-precision autocast.

``torch.autocast`` runs every matrix product in bf16, including the 4x4 pose products and the
point transforms of the geometry. bf16 keeps 8 bits of mantissa: a reprojected pixel at 1/4 KITTI
resolution would move by up to a pixel. The geometry functions are therefore wrapped so that they
run with autocast disabled, in the dtype of their (fp32 or fp64) inputs, whatever region calls them.
"""

from __future__ import annotations

import contextlib
import functools

import torch

_DEVICE_TYPES = ("cpu", "cuda")


def geometry_precision(fn):
    """Decorator: run ``fn`` with autocast disabled on every device type where it is enabled."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        enabled = [d for d in _DEVICE_TYPES if torch.is_autocast_enabled(d)]
        if not enabled:
            return fn(*args, **kwargs)
        with contextlib.ExitStack() as stack:
            for device_type in enabled:
                stack.enter_context(torch.autocast(device_type, enabled=False))
            return fn(*args, **kwargs)

    return wrapper


def geometry_dtype(dtype: torch.dtype) -> torch.dtype:
    """The dtype geometry runs in next to features of ``dtype``: fp32 for bf16/fp16, else ``dtype``."""
    return torch.float32 if dtype in (torch.bfloat16, torch.float16) else dtype
