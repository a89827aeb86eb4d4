"""Pairwise plane-sweep cost volume (the paper's ``C^j_kd = Phi[Psi_ij(x_k, z_d)]``).

For each pair (keyframe, frame j) and each depth hypothesis ``z_d``, every keyframe pixel is
back-projected at ``z_d``, moved into frame j by ``g_j g_key^-1`` and projected; frame j's features
are sampled bilinearly there and concatenated with the keyframe's own features. Samples that fall
outside frame j, or behind its camera, are zero.
"""

from __future__ import annotations

import torch

from .._checks import check_shape
from ..geometry import relative_pose, reproject, sample
from ..geometry._precision import geometry_dtype


def plane_sweep(features: torch.Tensor, poses: torch.Tensor, intrinsics: torch.Tensor,
                depths: torch.Tensor) -> torch.Tensor:
    """Frames 1..N-1's features sampled on the keyframe's depth planes: ``Phi(F_j, Psi_kj(x, z_d))``.

    Args:
        features: ``[B, N, C, h, w]`` features of every frame (only frames 1..N-1 are sampled).
        poses: ``[B, N, 4, 4]`` world-to-camera poses (translation in the unit of ``depths``).
        intrinsics: ``[B, 4]`` at the features' resolution.
        depths: ``[D]`` depth hypotheses.

    Returns:
        ``[B, N-1, C, D, h, w]``, zero where the sample falls outside frame j or behind its camera,
        in fp32 for bf16/fp16 features (the sampler runs in fp32; the caller adds the keyframe's
        features and casts once, in the layout it needs, instead of casting here and again there).
    """
    B, N, C, h, w = features.shape
    D, E = depths.shape[0], N - 1
    # the geometry in fp32 (or fp64) even when the features are bf16: 8 bits of mantissa would put
    # the sample points a pixel or more off
    geo = geometry_dtype(features.dtype)
    T = relative_pose(poses[:, :1], poses[:, 1:]).to(geo)  # [B, E, 4, 4] keyframe -> j
    # one constant depth map per (batch, pair, hypothesis): Psi for every plane in one call
    planes = depths.to(geo).view(1, 1, D, 1, 1).expand(B, E, D, h, w).reshape(B * E * D, h, w)
    T_all = T[:, :, None].expand(B, E, D, 4, 4).reshape(B * E * D, 4, 4)
    K_all = intrinsics.to(geo)[:, None].expand(B, E * D, 4).reshape(B * E * D, 4)
    coords, in_front = reproject(planes, T_all, K_all, return_valid=True)
    # points behind frame j's camera: moved far outside the image, where the sampler returns an
    # exact zero (cheaper than masking the sampled volume afterwards)
    coords = torch.where(in_front[..., None], coords, torch.full_like(coords, -1e4))

    # sample all D planes of pair (b, j) at once: a [D*h, w] grid on frame j's [h, w] features
    warped = sample(features[:, 1:].reshape(B * E, C, h, w).to(geo), coords.view(B * E, D * h, w, 2))
    return warped.view(B, E, C, D, h, w)


def pairwise_cost_volume(features: torch.Tensor, poses: torch.Tensor, intrinsics: torch.Tensor,
                         depths: torch.Tensor) -> torch.Tensor:
    """Build the keyframe-vs-frame-j volumes for j = 1..N-1.

    Args:
        features: ``[B, N, L, h, w]`` features of every frame, keyframe first.
        poses: ``[B, N, 4, 4]`` world-to-camera poses (translation in the same unit as ``depths``).
        intrinsics: ``[B, 4]`` at the features' resolution.
        depths: ``[D]`` depth hypotheses.

    Returns:
        ``[B, N-1, 2L, D, h, w]``: keyframe features, then frame j's features sampled at
        ``Psi_kj(x, z_d)``.

    Example:
        >>> f = torch.rand(1, 2, 4, 6, 8)
        >>> K = torch.tensor([[8.0, 8.0, 3.5, 2.5]])
        >>> vol = pairwise_cost_volume(f, torch.eye(4).repeat(1, 2, 1, 1), K, torch.tensor([1.0, 2.0]))
        >>> vol.shape, torch.allclose(vol[0, 0, 4:, 1], f[0, 1], atol=1e-6)  # identity pose: no shift
        (torch.Size([1, 1, 8, 2, 6, 8]), True)
    """
    check_shape("features", features, ["B", "N", "L", "h", "w"])
    B, N, L, h, w = features.shape
    check_shape("poses", poses, [B, N, 4, 4])
    check_shape("intrinsics", intrinsics, [B, 4])
    check_shape("depths", depths, ["D"])
    D, E = depths.shape[0], N - 1
    warped = plane_sweep(features, poses, intrinsics, depths).to(features.dtype)
    key = features[:, :1, :, None].expand(B, E, L, D, h, w)
    return torch.cat([key, warped], dim=2)
