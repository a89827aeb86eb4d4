"""Training augmentation: colour (gamma, brightness, per-channel gain), flips, motion, exposure and blur.

Every random draw comes from an explicit ``torch.Generator`` so that a resumed run repeats the
augmentation of an uninterrupted one. A flip mirrors images and depth maps, maps the intrinsics
(``cx' = W - 1 - cx``) and conjugates the poses by ``diag(-1, 1, 1, 1)`` (DESIGN.md section 2), so
the geometry of the flipped clip is exact. Motion augmentation (still frames and pure rotations of
the non-key frames) is exact too: a camera turning about its centre sees a homography of its image,
``K R K^-1``, whatever the depth, and its pose becomes ``[R | 0] @ g``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import torch
from kornia.filters import motion_blur

from ..data.clip import Clip
from ..geometry import flip_intrinsics, flip_poses, rotate_view, so3_exp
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


def motion_augment(clip: Clip, cfg: AugmentConfig, gen: torch.Generator) -> Clip:
    """Still frames and pure rotations of the non-key frames, images and poses changed together.

    Each non-key frame j is replaced, with probability ``cfg.still_p``, by the keyframe (image and
    pose: a camera that did not move), then turned, with probability ``cfg.rotation_p``, by
    ``R = exp(w)``, ``w`` uniform in ``[-rotation_deg, rotation_deg]`` degrees per axis: its image
    becomes the homography ``K R K^-1`` of the old one and its pose ``[R | 0] @ g_j``. The keyframe,
    its depth and masks are untouched, so the supervision stays exact.
    """
    n = clip.images.shape[0]
    if n < 2 or not cfg.moves_frames:
        return clip
    still = torch.rand(n - 1, generator=gen) < cfg.still_p
    turn = torch.rand(n - 1, generator=gen) < cfg.rotation_p
    w = (2 * torch.rand(n - 1, 3, generator=gen) - 1) * math.radians(cfg.rotation_deg)
    turn &= cfg.rotation_deg > 0
    if not (still.any() or turn.any()):
        return clip
    images, poses = clip.images.clone(), clip.poses.clone()
    images[1:][still] = clip.images[0]
    poses[1:][still] = clip.poses[0]
    if turn.any():
        j = torch.nonzero(turn).squeeze(1) + 1
        R = so3_exp(w[turn].to(torch.float64))
        K = clip.intrinsics.expand(len(j), 4)
        images[j] = rotate_view(images[j], K, R).clamp(0.0, 255.0)
        lift = torch.eye(4, dtype=torch.float64).repeat(len(j), 1, 1)
        lift[:, :3, :3] = R
        poses[j] = (lift @ poses[j].to(torch.float64)).to(poses.dtype)
    return replace(clip, images=images, poses=poses)


def frame_augment(images: torch.Tensor, cfg: AugmentConfig, gen: torch.Generator) -> torch.Tensor:
    """Per-frame motion blur and exposure: what a hand-held camera changes from one frame to the next.

    Each frame, with probability ``cfg.blur_p``, is blurred along a line at a random angle, of an
    odd length drawn from 3 to ``cfg.blur_px`` pixels (a centred streak: no pixel moves on
    average), then its levels are scaled by ``1 + u``, ``u`` uniform in ``+-cfg.frame_gain`` (an
    auto exposure that follows the view; a multiplicative change survives the camera's gamma).
    The networks must match frames whose brightness differs: trained without it, the indoor motion
    network's rotation error grows from 1.83 to 4.26 degrees under a +-15 % change, worse than
    identity poses (``benchmarks/frame_changes.py``).

    Args:
        images: ``[N, 3, H, W]`` in [0, 255].

    Returns:
        ``[N, 3, H, W]`` in [0, 255].
    """
    n = images.shape[0]
    blur = torch.rand(n, generator=gen) < cfg.blur_p
    lengths = 3 + 2 * torch.randint(0, (cfg.blur_px - 1) // 2, (n,), generator=gen)
    angles = 180.0 * torch.rand(n, generator=gen)
    gains = 1.0 + cfg.frame_gain * (2 * torch.rand(n, generator=gen) - 1)
    frames = [motion_blur(f[None], int(k), float(a), 0.0)[0] if b else f
              for f, b, k, a in zip(images, blur, lengths, angles)]
    return (torch.stack(frames) * gains.to(images.dtype).view(n, 1, 1, 1)).clamp(0.0, 255.0)


def augment_clip(clip: Clip, cfg: AugmentConfig, gen: torch.Generator) -> Clip:
    """Apply the configured augmentation to one (unbatched) clip: flip, motion, colour, then per frame."""
    if cfg.flip and torch.rand((), generator=gen) < 0.5:
        clip = flip_clip(clip)
    clip = motion_augment(clip, cfg, gen)
    if cfg.color:
        clip = replace(clip, images=color_augment(clip.images, cfg, gen))
    if cfg.blur_p > 0 or cfg.frame_gain > 0:  # off: no draw taken, so older runs resume unchanged
        clip = replace(clip, images=frame_augment(clip.images, cfg, gen))
    return clip
