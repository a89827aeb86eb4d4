"""Bilinear resampling ``Phi``: bring view j into the keyframe through ``Psi``."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from .._checks import check_shape
from .camera import reproject, rotation_homography


def sample(image: torch.Tensor, coords: torch.Tensor, return_valid: bool = False):
    """``Phi``: bilinear sample of ``image`` at pixel coordinates, zero outside the image.

    Pixel centres are at integer coordinates, so ``align_corners=True`` maps ``u = 0`` and
    ``u = W - 1`` onto the first and last pixel centres.

    Args:
        image: ``[B, C, H, W]``.
        coords: ``[B, h, w, 2]`` coordinates ``(u, v)`` in ``image``'s pixels.
        return_valid: also return ``[B, h, w]``, true where ``coords`` lies inside the image.

    Returns:
        ``[B, C, h, w]`` (and the mask when asked).
    """
    check_shape("image", image, ["B", "C", "H", "W"])
    check_shape("coords", coords, [image.shape[0], "h", "w", 2])
    H, W = image.shape[-2:]
    u, v = coords[..., 0], coords[..., 1]
    gx = 2 * u / max(W - 1, 1) - 1
    gy = 2 * v / max(H - 1, 1) - 1
    grid = torch.stack([gx, gy], dim=-1)
    if image.dtype in (torch.bfloat16, torch.float16):
        # grid_sample needs one dtype; a bf16 grid would put the samples up to a pixel off, so
        # reduced-precision features are sampled in fp32 and the result cast back
        out = F.grid_sample(image.float(), grid.float(), mode="bilinear", padding_mode="zeros", align_corners=True)
        out = out.to(image.dtype)
    else:
        out = F.grid_sample(image, grid.to(image.dtype), mode="bilinear", padding_mode="zeros", align_corners=True)
    if return_valid:
        # a thousandth of a pixel of slack absorbs float32 round-off at the border pixels
        tol = 1e-3
        inside = (u >= -tol) & (u <= W - 1 + tol) & (v >= -tol) & (v <= H - 1 + tol)
        return out, inside
    return out


def warp(image_j: torch.Tensor, depth: torch.Tensor, T_ij: torch.Tensor, intrinsics: torch.Tensor):
    """``Phi(Psi(...))``: view j resampled into the keyframe's pixels.

    Each keyframe pixel is back-projected at its depth, moved into view j by ``T_ij`` and projected;
    view j is sampled there. A pixel is valid when its depth is positive, its point lies in front of
    camera j and its projection falls inside view j; invalid pixels are zero.

    Args:
        image_j: ``[B, C, H, W]`` view j.
        depth: ``[B, H, W]`` keyframe depth.
        T_ij: ``[B, 4, 4]`` keyframe-to-view-j motion ``g_j @ inv(g_key)``.
        intrinsics: ``[B, 4]``, the same for both views.

    Returns:
        ``(warped [B, C, H, W], valid [B, H, W] bool)``.

    Example:
        >>> img = torch.rand(1, 3, 4, 5)
        >>> out, valid = warp(img, torch.ones(1, 4, 5), torch.eye(4)[None], torch.tensor([[4.0, 4, 2, 1.5]]))
        >>> torch.allclose(out, img, atol=1e-6) and bool(valid.all())
        True
    """
    check_shape("image_j", image_j, ["B", "C", "H", "W"])
    check_shape("depth", depth, [image_j.shape[0], image_j.shape[2], image_j.shape[3]])
    coords, geometric_ok = reproject(depth, T_ij, intrinsics, return_valid=True)
    warped, inside = sample(image_j, coords, return_valid=True)
    valid = geometric_ok & inside
    return warped * valid[:, None].to(warped.dtype), valid


def rotate_view(image: torch.Tensor, intrinsics: torch.Tensor, rotation: torch.Tensor) -> torch.Tensor:
    """The image the same camera takes after turning by ``rotation`` about its centre (exact).

    A pure rotation moves every pixel by the homography ``K R K^-1`` whatever the scene's depth
    (:func:`~deepv2cd.geometry.camera.rotation_homography`); the new view is the old one resampled
    through it with kornia's ``warp_perspective``. Pixels that come from outside the old view are
    zero. The camera's world-to-camera pose becomes ``[R | 0] @ g``.

    Args:
        image: ``[B, C, H, W]``.
        intrinsics: ``[B, 4]``.
        rotation: ``[B, 3, 3]`` applied to camera coordinates (``X' = R X``).

    Returns:
        ``[B, C, H, W]``.

    Example:
        >>> img = torch.rand(1, 3, 4, 5)
        >>> out = rotate_view(img, torch.tensor([[4.0, 4, 2, 1.5]]), torch.eye(3)[None])
        >>> torch.allclose(out, img, atol=1e-5)
        True
    """
    from kornia.geometry.transform import warp_perspective

    check_shape("image", image, ["B", "C", "H", "W"])
    check_shape("intrinsics", intrinsics, [image.shape[0], 4])
    check_shape("rotation", rotation, [image.shape[0], 3, 3])
    H = rotation_homography(intrinsics.to(torch.float64), rotation.to(torch.float64))
    # align_corners=True: pixel centres at integer coordinates, as everywhere in this package
    return warp_perspective(image, H.to(image.dtype), image.shape[-2:], mode="bilinear", padding_mode="zeros",
                            align_corners=True)
