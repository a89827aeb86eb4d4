"""Training augmentation: colour (gamma, brightness, per-channel gain) and horizontal flips.

Every random draw comes from an explicit ``torch.Generator`` so that a resumed run repeats the
augmentation of an uninterrupted one. A flip mirrors images and depth maps, maps the intrinsics
(``cx' = W - 1 - cx``) and conjugates the poses by ``diag(-1, 1, 1, 1)`` (DESIGN.md section 2), so
the geometry of the flipped clip is exact.
"""

from __future__ import annotations

from dataclasses import replace

import torch

from ..data.clip import Clip
from ..geometry import flip_intrinsics, flip_poses
from .config import AugmentConfig


def _uniform(gen: torch.Generator, lo_hi: tuple[float, float], shape=()) -> torch.Tensor:
    lo, hi = lo_hi
    return lo + (hi - lo) * torch.rand(shape, generator=gen)


def color_augment(images: torch.Tensor, cfg: AugmentConfig, gen: torch.Generator) -> torch.Tensor:
    """Gamma, brightness and per-channel gain, each applied with probability ``cfg.p``.

    The same change applies to every frame of the clip (the frames were taken by one camera).

    Args:
        images: ``[N, 3, H, W]`` in [0, 255].

    Returns:
        ``[N, 3, H, W]`` in [0, 255].
    """
    x = images / 255.0
    if torch.rand((), generator=gen) < cfg.p:
        x = x.clamp_min(0) ** _uniform(gen, cfg.gamma)
    if torch.rand((), generator=gen) < cfg.p:
        x = x * _uniform(gen, cfg.brightness)
    if torch.rand((), generator=gen) < cfg.p:
        x = x * _uniform(gen, cfg.gain, (1, 3, 1, 1))
    return (x * 255.0).clamp(0.0, 255.0)


def flip_clip(clip: Clip) -> Clip:
    """The horizontally mirrored clip with its exact geometry (images, depth, masks, K, poses)."""
    width = clip.images.shape[-1]
    return replace(
        clip,
        images=clip.images.flip(-1),
        intrinsics=flip_intrinsics(clip.intrinsics, width),
        poses=flip_poses(clip.poses),
        depth=clip.depth.flip(-1),
        depth_dense=None if clip.depth_dense is None else clip.depth_dense.flip(-1),
        dynamic=None if clip.dynamic is None else clip.dynamic.flip(-1),
        meta={**clip.meta, "flipped": True} if isinstance(clip.meta, dict) else clip.meta,
    )


def augment_clip(clip: Clip, cfg: AugmentConfig, gen: torch.Generator) -> Clip:
    """Apply the configured augmentation to one (unbatched) clip."""
    if cfg.flip and torch.rand((), generator=gen) < 0.5:
        clip = flip_clip(clip)
    if cfg.color:
        clip = replace(clip, images=color_augment(clip.images, cfg, gen))
    return clip
