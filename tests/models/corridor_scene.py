"""An analytic test scene: a textured corridor ray-cast from a camera driving forward."""

from __future__ import annotations

import math

import torch

from deepv2cd.data import Clip


def _rot_y(angle: float) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    return torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=torch.float64)


# planes n . X = offset in world coordinates (camera y axis points down): ground, ceiling, walls, end
_PLANES = [
    ((0.0, 1.0, 0.0), 1.6),
    ((0.0, 1.0, 0.0), -4.0),
    ((1.0, 0.0, 0.0), -4.0),
    ((1.0, 0.0, 0.0), 4.5),
    ((0.0, 0.0, 1.0), 45.0),
]


def _texture(plane: int, X: torch.Tensor) -> torch.Tensor:
    """Colour ``[3, ...]`` from the surface's own coordinates, so every view sees the same texture."""
    n = torch.tensor(_PLANES[plane][0], dtype=X.dtype)
    # two in-plane coordinates: drop the normal's axis
    axes = [i for i in range(3) if n[i] == 0]
    a, b = X[..., axes[0]], X[..., axes[1]]
    chans = []
    for c in range(3):
        ph = 1.3 * plane + 2.1 * c
        chans.append(128 + 55 * torch.sin(1.7 * a + ph) * torch.cos(1.3 * b - ph)
                     + 35 * torch.sin(0.6 * a - 0.9 * b + 0.5 * ph) + 20 * torch.sign(torch.sin(0.8 * a + 0.4 * b)))
    return torch.stack(chans).clamp(0, 255)


def render_corridor(height: int, width: int, frames: int, step: float = 0.8, yaw: float = 0.02,
                    keyframe_first: bool = True) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Ray-cast a textured corridor seen by a camera driving forward.

    Returns:
        images ``[N, 3, H, W]`` (0-255), depths ``[N, H, W]`` metres, poses ``[N, 4, 4]``
        world-to-camera (frame 0 the identity), intrinsics ``[4]``.
    """
    f = 0.6 * width
    K = torch.tensor([f, f, (width - 1) / 2, (height - 1) / 2], dtype=torch.float64)
    v, u = torch.meshgrid(torch.arange(height, dtype=torch.float64), torch.arange(width, dtype=torch.float64),
                          indexing="ij")
    rays = torch.stack([(u - K[2]) / K[0], (v - K[3]) / K[1], torch.ones_like(u)], dim=-1)  # camera z = 1
    images, depths, poses = [], [], []
    for t in range(frames):
        R_cw = _rot_y(yaw * t)
        centre = torch.tensor([0.05 * t, 0.02 * t, step * t], dtype=torch.float64)
        dirs = rays @ R_cw.T
        best = torch.full((height, width), math.inf, dtype=torch.float64)
        which = torch.zeros(height, width, dtype=torch.long)
        for k, (n, off) in enumerate(_PLANES):
            n = torch.tensor(n, dtype=torch.float64)
            denom = dirs @ n
            lam = (off - n @ centre) / torch.where(denom.abs() < 1e-9, torch.full_like(denom, 1e-9), denom)
            hit = (lam > 0) & (lam < best)
            best = torch.where(hit, lam, best)
            which = torch.where(hit, torch.full_like(which, k), which)
        X = centre + best[..., None] * dirs
        img = torch.zeros(3, height, width, dtype=torch.float64)
        for k in range(len(_PLANES)):
            img = torch.where(which == k, _texture(k, X), img)
        g = torch.eye(4, dtype=torch.float64)
        g[:3, :3] = R_cw.T
        g[:3, 3] = -R_cw.T @ centre
        images.append(img)
        depths.append(best)  # the ray has camera z = 1, so the ray parameter is the depth
        poses.append(g)
    return (torch.stack(images).float(), torch.stack(depths).float(), torch.stack(poses).float(), K.float())


def corridor_clip(height: int = 32, width: int = 64, frames: int = 3) -> Clip:
    images, depths, poses, K = render_corridor(height, width, frames)
    return Clip(images=images, intrinsics=K, poses=poses, depth=depths[0], depth_dense=depths[0],
                meta={"dataset": "corridor"})
