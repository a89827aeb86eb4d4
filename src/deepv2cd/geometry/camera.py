"""Pinhole camera: projection ``pi``, back-projection ``pi_inv``, reprojection ``Psi``, induced flow.

Intrinsics are ``[fx, fy, cx, cy]`` in pixels with pixel centres at integer coordinates
(DESIGN.md section 2). Depth is the z coordinate of the point in the camera frame.
"""

from __future__ import annotations

import torch

from .._checks import check_intrinsics, check_shape
from ._precision import geometry_precision

# Points closer than this to the camera plane are treated as behind it: they are projected with
# z clamped to this value (finite coordinates) and flagged invalid by ``project(..., return_valid)``.
MIN_DEPTH = 1e-4


def pixel_grid(height: int, width: int, dtype=torch.float32, device=None) -> torch.Tensor:
    """Pixel-centre coordinates ``(u, v)`` of an ``H x W`` image.

    Returns:
        ``[H, W, 2]`` with ``grid[v, u] == (u, v)``.
    """
    v, u = torch.meshgrid(
        torch.arange(height, dtype=dtype, device=device),
        torch.arange(width, dtype=dtype, device=device),
        indexing="ij",
    )
    return torch.stack([u, v], dim=-1)


def _expand_intrinsics(K: torch.Tensor, ndim: int) -> torch.Tensor:
    """Give ``K [B, 4]`` singleton dims so it broadcasts against ``[B, ..., 4]`` of rank ``ndim``."""
    return K.reshape(K.shape[0], *([1] * (ndim - 2)), 4)


@geometry_precision
def backproject(depth: torch.Tensor, intrinsics: torch.Tensor) -> torch.Tensor:
    """``pi_inv``: lift every pixel to the 3D point at its depth, ``Z [(u - cx)/fx, (v - cy)/fy, 1]``.

    Args:
        depth: ``[B, H, W]``, any unit (the points come out in the same unit).
        intrinsics: ``[B, 4]`` = ``[fx, fy, cx, cy]``.

    Returns:
        ``[B, H, W, 3]`` points in the camera frame.

    Example:
        >>> X = backproject(torch.full((1, 2, 2), 5.0), torch.tensor([[1.0, 1.0, 0.0, 0.0]]))
        >>> X[0, 1, 1]
        tensor([5., 5., 5.])
    """
    check_shape("depth", depth, ["B", "H", "W"])
    check_intrinsics("intrinsics", intrinsics)
    check_shape("intrinsics", intrinsics, [depth.shape[0], 4])
    B, H, W = depth.shape
    grid = pixel_grid(H, W, depth.dtype, depth.device)
    fx, fy, cx, cy = (intrinsics.to(depth.dtype)[:, i, None, None] for i in range(4))
    x = (grid[..., 0] - cx) / fx
    y = (grid[..., 1] - cy) / fy
    return torch.stack([x * depth, y * depth, depth], dim=-1)


@geometry_precision
def project(points: torch.Tensor, intrinsics: torch.Tensor, return_valid: bool = False):
    """``pi``: pinhole projection ``[fx X/Z + cx, fy Y/Z + cy]``.

    Points with ``Z < MIN_DEPTH`` are projected with ``Z`` clamped (finite coordinates, never NaN)
    and reported invalid.

    Args:
        points: ``[B, ..., 3]``.
        intrinsics: ``[B, 4]``.
        return_valid: also return the ``[B, ...]`` boolean mask of points in front of the camera.

    Returns:
        ``[B, ..., 2]`` pixel coordinates (and the mask when asked).

    Example:
        >>> project(torch.tensor([[[2.0, 0.0, 2.0]]]), torch.tensor([[10.0, 10.0, 5.0, 5.0]]))
        tensor([[[15.,  5.]]])
    """
    check_shape("points", points, ["B", "...", 3])
    check_intrinsics("intrinsics", intrinsics)
    check_shape("intrinsics", intrinsics, [points.shape[0], 4])
    K = _expand_intrinsics(intrinsics.to(points.dtype), points.dim())
    X, Y, Z = points.unbind(-1)
    valid = Z >= MIN_DEPTH
    Z_safe = torch.where(valid, Z, torch.full_like(Z, MIN_DEPTH))
    u = K[..., 0] * X / Z_safe + K[..., 2]
    v = K[..., 1] * Y / Z_safe + K[..., 3]
    uv = torch.stack([u, v], dim=-1)
    return (uv, valid) if return_valid else uv


@geometry_precision
def transform_points(T: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Apply rigid transforms ``T [B, 4, 4]`` to points ``[B, ..., 3]``."""
    check_shape("T", T, ["B", 4, 4])
    check_shape("points", points, [T.shape[0], "...", 3])
    R = T[:, :3, :3].to(points.dtype)
    t = T[:, :3, 3].to(points.dtype)
    shape = points.shape
    flat = points.reshape(shape[0], -1, 3)
    out = flat @ R.transpose(1, 2) + t[:, None, :]
    return out.reshape(shape)


@geometry_precision
def reproject(depth: torch.Tensor, T_ij: torch.Tensor, intrinsics: torch.Tensor, return_valid: bool = False):
    """``Psi``: where each pixel of view i lands in view j, ``pi(g_ij pi_inv(x, Z))``.

    Args:
        depth: ``[B, H, W]`` depth of view i.
        T_ij: ``[B, 4, 4]`` relative motion ``g_j @ inv(g_i)``.
        intrinsics: ``[B, 4]``.
        return_valid: also return ``[B, H, W]``: positive source depth and in front of camera j.

    Returns:
        ``[B, H, W, 2]`` coordinates in view j (and the mask when asked).

    Example:
        >>> T = torch.eye(4)[None]
        >>> uv = reproject(torch.ones(1, 2, 3), T, torch.tensor([[1.0, 1.0, 1.0, 1.0]]))
        >>> torch.equal(uv[0], pixel_grid(2, 3))
        True
    """
    points = backproject(depth, intrinsics)
    check_shape("T_ij", T_ij, [depth.shape[0], 4, 4])
    uv, in_front = project(transform_points(T_ij, points), intrinsics, return_valid=True)
    if return_valid:
        return uv, in_front & (depth > 0)
    return uv


@geometry_precision
def induced_flow(depth: torch.Tensor, T_ij: torch.Tensor, intrinsics: torch.Tensor) -> torch.Tensor:
    """Optical flow from view i to view j induced by depth and camera motion: ``Psi(x) - x``.

    Args:
        depth: ``[B, H, W]``; T_ij: ``[B, 4, 4]``; intrinsics: ``[B, 4]``.

    Returns:
        ``[B, H, W, 2]`` flow in pixels.
    """
    uv = reproject(depth, T_ij, intrinsics)
    return uv - pixel_grid(depth.shape[1], depth.shape[2], uv.dtype, uv.device)


@geometry_precision
def translation_parallax(depth: torch.Tensor, T_ij: torch.Tensor, intrinsics: torch.Tensor,
                         return_valid: bool = False):
    """How far the translation of ``T_ij`` alone moves each pixel: ``|pi(R X + t) - pi(R X)|``.

    This is the parallax a multi-view depth rests on. A camera that only turns moves every pixel by
    a homography, whatever its depth (:func:`rotation_homography`), so only this part of the
    motion tells depths apart; where it is below a pixel, a cost volume cannot triangulate and the
    depth comes from the image's appearance alone.

    Args:
        depth: ``[B, H, W]`` depth of view i; T_ij: ``[B, 4, 4]`` ``g_j inv(g_i)``; intrinsics: ``[B, 4]``.
        return_valid: also return ``[B, H, W]``: positive depth, in front of camera j with and
            without the translation.

    Returns:
        ``[B, H, W]`` pixels (and the mask when asked).

    Example:
        >>> T = torch.eye(4)[None]; T[0, 0, 3] = 0.5          # half a metre sideways
        >>> p = translation_parallax(torch.full((1, 2, 2), 10.0), T, torch.tensor([[100.0, 100, 1, 1]]))
        >>> p[0, 0, 0].item()                                 # fx * tx / Z
        5.0
    """
    points = backproject(depth, intrinsics)
    check_shape("T_ij", T_ij, [depth.shape[0], 4, 4])
    turned = transform_points(_rotation_only(T_ij), points)  # R X
    uv_full, front_full = project(transform_points(T_ij, points), intrinsics, return_valid=True)
    uv_turned, front_turned = project(turned, intrinsics, return_valid=True)
    parallax = (uv_full - uv_turned).norm(dim=-1)
    if return_valid:
        return parallax, front_full & front_turned & (depth > 0)
    return parallax


def _rotation_only(T: torch.Tensor) -> torch.Tensor:
    """``T [B, 4, 4]`` with its translation set to zero."""
    R = T.clone()
    R[:, :3, 3] = 0
    return R


# --- intrinsics under image transforms ------------------------------------------------------------


def scale_intrinsics(intrinsics: torch.Tensor, sx: float, sy: float | None = None) -> torch.Tensor:
    """Intrinsics of the image scaled by ``(sx, sy)``: ``f' = s f``, ``c' = s (c + 0.5) - 0.5``.

    The half-pixel terms keep integer pixel centres: the image's outer edge (at -0.5 and W - 0.5)
    maps onto the scaled image's outer edge. Use ``s = 0.25`` for features at 1/4 resolution.

    Args:
        intrinsics: ``[..., 4]``.

    Returns:
        ``[..., 4]``.
    """
    check_intrinsics("intrinsics", intrinsics)
    sy = sx if sy is None else sy
    fx, fy, cx, cy = intrinsics.unbind(-1)
    return torch.stack([fx * sx, fy * sy, (cx + 0.5) * sx - 0.5, (cy + 0.5) * sy - 0.5], dim=-1)


def resize_intrinsics(intrinsics: torch.Tensor, old_size: tuple[int, int], new_size: tuple[int, int]):
    """Intrinsics after resizing an image from ``old_size`` to ``new_size`` (both ``(H, W)``)."""
    (h0, w0), (h1, w1) = old_size, new_size
    if min(h0, w0, h1, w1) <= 0:
        raise ValueError(f"image sizes must be positive, got old_size={old_size}, new_size={new_size}")
    return scale_intrinsics(intrinsics, w1 / w0, h1 / h0)


def crop_intrinsics(intrinsics: torch.Tensor, top: int, left: int) -> torch.Tensor:
    """Intrinsics after cropping ``top`` rows and ``left`` columns off an image: ``c' = c - offset``."""
    check_intrinsics("intrinsics", intrinsics)
    offset = torch.tensor([0.0, 0.0, left, top], dtype=intrinsics.dtype, device=intrinsics.device)
    return intrinsics - offset


def flip_intrinsics(intrinsics: torch.Tensor, width: int) -> torch.Tensor:
    """Intrinsics of the horizontally flipped image: ``cx' = W - 1 - cx``."""
    check_intrinsics("intrinsics", intrinsics)
    out = intrinsics.clone()
    out[..., 2] = width - 1 - intrinsics[..., 2]
    return out


@geometry_precision
def flip_poses(poses: torch.Tensor) -> torch.Tensor:
    """World-to-camera poses of the mirrored scene seen in flipped images: ``D g D``, ``D = diag(-1,1,1,1)``.

    Mirroring the x axis of every camera and of the world keeps each pose a proper rotation, and a
    point ``X`` of camera i maps to ``D X``, which projects to ``W - 1 - u`` with flipped intrinsics.

    Args:
        poses: ``[..., 4, 4]``.
    """
    check_shape("poses", poses, ["...", 4, 4])
    D = torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0], dtype=poses.dtype, device=poses.device))
    return D @ poses @ D


# --- pure camera rotation ---------------------------------------------------------------------------


def intrinsics_matrix(intrinsics: torch.Tensor) -> torch.Tensor:
    """The 3x3 calibration matrix ``K`` of ``[fx, fy, cx, cy]``.

    Args:
        intrinsics: ``[..., 4]``.

    Returns:
        ``[..., 3, 3]``.

    Example:
        >>> intrinsics_matrix(torch.tensor([100.0, 90.0, 50.0, 40.0]))
        tensor([[100.,   0.,  50.],
                [  0.,  90.,  40.],
                [  0.,   0.,   1.]])
    """
    check_intrinsics("intrinsics", intrinsics)
    fx, fy, cx, cy = intrinsics.unbind(-1)
    zero, one = torch.zeros_like(fx), torch.ones_like(fx)
    rows = [torch.stack([fx, zero, cx], -1), torch.stack([zero, fy, cy], -1), torch.stack([zero, zero, one], -1)]
    return torch.stack(rows, dim=-2)


@geometry_precision
def rotation_homography(intrinsics: torch.Tensor, rotation: torch.Tensor) -> torch.Tensor:
    """Pixel map ``x' ~ K R K^-1 x`` from a camera to the same camera rotated by ``R`` about its centre.

    A camera that turns without moving sees every point ``X`` at ``R X``, whatever its depth, so
    its new image is an exact homography of the old one (up to the pixels that leave the view).

    Args:
        intrinsics: ``[..., 4]``.
        rotation: ``[..., 3, 3]``, the rotation applied to camera coordinates.

    Returns:
        ``[..., 3, 3]``.
    """
    check_shape("rotation", rotation, ["...", 3, 3])
    K = intrinsics_matrix(intrinsics).to(rotation.dtype)
    return K @ rotation @ torch.linalg.inv(K)
