"""Photometric error (SSIM + L1, Monodepth2's per-pixel minimum over the reference views)."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from .depth import masked_mean


def photometric_error(target: torch.Tensor, warped: torch.Tensor, alpha: float = 0.85) -> torch.Tensor:
    """Per-pixel ``alpha (1 - SSIM) / 2 + (1 - alpha) |I - I'|`` with a 3x3 SSIM (kornia).

    Args:
        target, warped: ``[B, 3, H, W]`` in [0, 255].

    Returns:
        ``[B, H, W]``.
    """
    from kornia.metrics import ssim

    a, b = target / 255.0, warped / 255.0
    s = ssim(a, b, window_size=3, padding="same").mean(1)
    l1 = (a - b).abs().mean(1)
    return alpha * (1 - s) / 2 + (1 - alpha) * l1


def photometric_loss(target: torch.Tensor, warped: Sequence[torch.Tensor], valid: Sequence[torch.Tensor],
                     alpha: float = 0.85) -> torch.Tensor:
    """``L_photo`` with Monodepth2's minimum fusion: per pixel, the smallest error over the views.

    A view whose warp is invalid at a pixel does not compete there; pixels no view sees are ignored.

    Args:
        target: ``[B, 3, H, W]`` keyframe.
        warped: views warped into the keyframe, each ``[B, 3, H, W]``.
        valid: their validity masks, each ``[B, H, W]`` bool.
    """
    if len(warped) == 0 or len(warped) != len(valid):
        raise ValueError(f"warped, valid: expected the same non-zero number of views, got {len(warped)}, {len(valid)}")
    errors = torch.stack([photometric_error(target, w, alpha) for w in warped], dim=1)
    masks = torch.stack(list(valid), dim=1)
    errors = torch.where(masks, errors, torch.full_like(errors, float("inf")))
    best = errors.min(dim=1).values
    seen = masks.any(dim=1)
    return masked_mean(torch.where(seen, best, torch.zeros_like(best)), seen)


# --- sequences and totals -------------------------------------------------------------------------
