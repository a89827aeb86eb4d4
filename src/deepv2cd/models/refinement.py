"""How ``predict`` runs the photometric pose refinement: at which size, with which pixel weights.

The networks see the frames at the model's size (64 x 192 for the driving model); the frames a user
gives are usually several times larger, and their detail pins the poses down further. So the
alignment runs at up to ``config.refinement_scale`` times the network's size (never above the
input's), through the network's depth and sigma resized to it, with one pyramid level more per
doubling so that its coarsest level stays as coarse as at the network's size.
"""

from __future__ import annotations

import math
from dataclasses import replace

import torch

from ..geometry import PhotometricRefinement, refine_poses_photometric, resize_intrinsics, uncertainty_weights
from .inputs import as_clip_images, resize_clip


def refinement_size(input_size: tuple[int, int], net_size: tuple[int, int], scale: float) -> tuple[int, int]:
    """The size the refinement aligns at: the network's times ``min(scale, input / network)``.

    Example:
        >>> refinement_size((375, 1242), (64, 192), 2.0)
        (128, 384)
        >>> refinement_size((64, 192), (64, 192), 2.0)
        (64, 192)
    """
    factor = max(1.0, min(scale, input_size[0] / net_size[0], input_size[1] / net_size[1]))
    return round(net_size[0] * factor), round(net_size[1] * factor)


def extra_levels(size: tuple[int, int], net_size: tuple[int, int]) -> int:
    """Pyramid levels to add at ``size`` so the coarsest level is as coarse as at ``net_size``."""
    return max(0, round(math.log2(size[0] / net_size[0])))


def alignment_frames(clip: torch.Tensor, intrinsics: torch.Tensor, net_clip: torch.Tensor, scale: float,
                     resized: bool, given=None, order: list[int] | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """The frames ``predict`` aligns the poses on, and their intrinsics.

    Args:
        clip: ``[B, N, 3, H, W]`` the frames given (keyframe first); intrinsics: ``[B, 4]`` for them.
        net_clip: the same at the network's size; scale: ``config.refinement_scale`` (None: ``given``
            at its own size, as the five-point matching takes it); resized: whether the networks
            saw ``clip`` resized (else ``net_clip`` is ``clip``).
        given: other frames of the same views, any size (``predict(..., alignment_images=)``), in
            the caller's order; ``order`` puts them keyframe first.

    Returns:
        ``([B, N, 3, h, w], [B, 4])``: ``given`` (resized down to ``scale`` times the network's
        size where larger) when there are, else ``clip`` at up to ``scale`` times the network's
        size (never above its own).
    """
    size, net_size = tuple(clip.shape[-2:]), tuple(net_clip.shape[-2:])
    if given is not None:
        frames = as_clip_images(given)
        if frames.shape[:2] != clip.shape[:2]:
            raise ValueError(f"alignment_images: expected the clip's {clip.shape[0]} x {clip.shape[1]} frames, "
                             f"got {frames.shape[0]} x {frames.shape[1]}")
        frames = frames[:, order if order is not None else slice(None)].to(clip.device)
        own = tuple(frames.shape[-2:])
        K = resize_intrinsics(intrinsics, size, own)
        limit = own if scale is None else refinement_size(own, net_size, scale)
        if limit[0] < own[0] and limit[1] < own[1]:  # larger than the alignment's size: down to it
            return resize_clip(frames, own, limit), resize_intrinsics(K, own, limit)
        return frames, K
    ref_size = refinement_size(size, net_size, scale) if resized else net_size
    frames = net_clip if ref_size == net_size else resize_clip(clip, size, ref_size)
    return frames, resize_intrinsics(intrinsics, size, ref_size)


def align_poses(images: torch.Tensor, depth: torch.Tensor, sigma: torch.Tensor | None, poses: torch.Tensor,
                 intrinsics: torch.Tensor, settings: PhotometricRefinement, levels_added: int = 0) -> torch.Tensor:
    """Refined ``poses`` (their dtype) through ``depth``, each pixel weighed by ``sigma / depth`` if given.

    Runs in float32 outside autocast (the alignment solves its normal equations in float64). ``depth`` and
    ``sigma`` ``[B, H, W]`` are in the poses' translation unit, at the images' size.
    """
    depth = depth.detach().float()
    weights = None if sigma is None else uncertainty_weights(sigma.detach().float() / depth.clamp_min(1e-6))
    if levels_added:
        settings = replace(settings, levels=settings.levels + levels_added)
    with torch.autocast(images.device.type, enabled=False):
        refined, _ = refine_poses_photometric(images.float(), depth, poses.float(), intrinsics.float(), settings,
                                              weights)
    return refined.to(poses.dtype)
