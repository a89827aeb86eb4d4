"""Lens distortion: undistorting frames (and depth maps registered to them) to the pinhole the model assumes.

The model's geometry is a pinhole camera. Many sensors are not: the colour camera of TUM RGB-D's
Freiburg 1 sensor moves a corner pixel of its 640 x 480 frames by 24 pixels and a pixel half-way
to the corner by 4-5. Warps between views then do not follow any pose, and the alignment and the
cost volume are off by that much. The distortion is OpenCV's (Brown-Conrady) model with coefficients
``(k1, k2, p1, p2[, k3])``:

    x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)    (and y alike)

on normalised coordinates ``x = (u - cx) / fx``. :func:`undistort_image` resamples a frame into the
pinhole image of intrinsics ``new_intrinsics`` (default the same), as OpenCV's
``initUndistortRectifyMap(K, dist, None, new_K, ...)`` + ``remap`` do. With the same intrinsics the
corners of the pinhole image see past the frame's edge and stay empty; :func:`inner_intrinsics`
gives the least zoom for which every pixel is seen, so no black (and static) corner enters the
cost volume or the photometric alignment. The distorted positions come from
``kornia.geometry.calibration.distort_points``.

Example:
    >>> K = torch.tensor([517.3, 516.5, 318.6, 255.3])
    >>> dist = torch.tensor([0.2624, -0.9531, -0.0054, 0.0026, 1.1633])   # TUM fr1
    >>> image = torch.rand(3, 480, 640) * 255
    >>> pinhole, valid = undistort_image(image, K, dist)
    >>> pinhole.shape, valid.shape
    (torch.Size([3, 480, 640]), torch.Size([480, 640]))
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from kornia.geometry.calibration import distort_points

from .camera import intrinsics_matrix


def _as_distortion(dist) -> torch.Tensor:
    d = torch.as_tensor(dist, dtype=torch.float64).reshape(-1)
    if d.numel() not in (4, 5) or not torch.isfinite(d).all():
        raise ValueError(f"distortion: expected (k1, k2, p1, p2) or (k1, k2, p1, p2, k3), finite, got {d.tolist()}")
    return F.pad(d, (0, 5 - d.numel()))


def has_distortion(dist) -> bool:
    """Whether the coefficients move any pixel (``None`` or all zeros: a pinhole)."""
    return dist is not None and bool((_as_distortion(dist) != 0).any())


def _matrix(intrinsics, name: str) -> torch.Tensor:
    K4 = torch.as_tensor(intrinsics, dtype=torch.float64).reshape(-1)
    if K4.numel() != 4:
        raise ValueError(f"{name}: expected (fx, fy, cx, cy), got {K4.numel()} values")
    return intrinsics_matrix(K4)


def _distorted(points: torch.Tensor, intrinsics, dist, new_intrinsics=None) -> torch.Tensor:
    K = _matrix(intrinsics, "intrinsics")
    new_K = K if new_intrinsics is None else _matrix(new_intrinsics, "new_intrinsics")
    return distort_points(points, K, _as_distortion(dist), new_K)


def distortion_map(size: tuple[int, int], intrinsics, dist, new_intrinsics=None) -> torch.Tensor:
    """``[H, W, 2]`` float64: where each pixel ``(u, v)`` of the pinhole image lies in the distorted one.

    Args:
        size: ``(H, W)``; intrinsics: ``(fx, fy, cx, cy)`` of the distorted frame; dist:
        ``(k1, k2, p1, p2[, k3])``; new_intrinsics: the pinhole image's (default ``intrinsics``).
    """
    H, W = size
    v, u = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij")
    points = torch.stack([u, v], dim=-1).reshape(-1, 2)
    return _distorted(points, intrinsics, dist, new_intrinsics).reshape(H, W, 2)


def inner_intrinsics(size: tuple[int, int], intrinsics, dist) -> torch.Tensor:
    """``[4]`` float64 ``(s fx, s fy, cx, cy)``: the widest pinhole view of ``size`` (the smallest
    zoom ``s``; below 1 for a barrel lens, above 1 for a pincushion one) whose every pixel centre
    is seen inside the distorted frame of the same size, to a hundredth of a pixel of focal length.

    Example:
        >>> inner_intrinsics((480, 640), [517.3, 516.5, 318.6, 255.3], [0.2624, -0.9531, -0.0054, 0.0026, 1.1633])
        tensor([550.9337, 550.0816, 318.6000, 255.3000], dtype=torch.float64)
    """
    H, W = size
    K4 = torch.as_tensor(intrinsics, dtype=torch.float64).reshape(-1)
    _matrix(K4, "intrinsics")
    u, v = torch.arange(W, dtype=torch.float64), torch.arange(H, dtype=torch.float64)
    edge = torch.cat([torch.stack([u, torch.zeros_like(u)], -1), torch.stack([u, torch.full_like(u, H - 1.0)], -1),
                      torch.stack([torch.zeros_like(v), v], -1), torch.stack([torch.full_like(v, W - 1.0), v], -1)])

    def inside(s: float) -> bool:  # monotone: a larger zoom sees less of the frame
        p = _distorted(edge, K4, dist, torch.cat([K4[:2] * s, K4[2:]]))
        tol = 1e-6  # the identity maps the border onto itself
        return bool(((p[:, 0] >= -tol) & (p[:, 0] <= W - 1 + tol) & (p[:, 1] >= -tol) & (p[:, 1] <= H - 1 + tol)).all())

    if inside(1.0):  # widen the view while every pixel is still seen
        hi, lo = 1.0, 0.8
        while inside(lo):
            hi, lo = lo, lo * 0.8
            if lo < 0.05:
                raise ValueError("distortion: the view widens without end; are the coefficients right?")
    else:  # narrow it until every pixel is seen
        lo, hi = 1.0, 1.25
        while not inside(hi):
            lo, hi = hi, hi * 1.25
            if hi > 10:
                raise ValueError("distortion: no zoom up to 10x sees the frame everywhere; are the coefficients right?")
    while (hi - lo) * float(K4[:2].max()) > 0.01:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if inside(mid) else (mid, hi)
    return torch.cat([K4[:2] * hi, K4[2:]])


def undistort_image(image: torch.Tensor, intrinsics, dist, mode: str = "bilinear",
                    new_intrinsics=None) -> tuple[torch.Tensor, torch.Tensor]:
    """The pinhole image of ``new_intrinsics`` (default: the same as the distorted ``image``'s).

    Args:
        image: ``[C, H, W]`` or ``[B, C, H, W]`` (any float or integer dtype; returned as float32).
        intrinsics: ``(fx, fy, cx, cy)`` in pixels of ``image``.
        dist: ``(k1, k2, p1, p2[, k3])``, OpenCV's order.
        mode: ``"bilinear"`` for images, ``"nearest"`` for depth maps (no depth is invented across
            an edge; 0 = no depth stays 0).
        new_intrinsics: ``(fx, fy, cx, cy)`` of the pinhole image (:func:`inner_intrinsics` leaves
            no pixel empty).

    Returns:
        ``(image, valid)``: the resampled image (pixels whose source lies outside the frame are 0)
        and ``valid`` ``[H, W]`` bool, where the source lies inside.
    """
    if image.dim() not in (3, 4):
        raise ValueError(f"image: expected [C, H, W] or [B, C, H, W], got shape {list(image.shape)}")
    grid = undistortion_grid(tuple(image.shape[-2:]), intrinsics, dist, new_intrinsics)
    return resample(image, grid, mode), grid.valid


class UndistortionGrid:
    """Where every pixel of the pinhole image samples the distorted frame: ``grid`` ``[1, H, W, 2]``
    in ``grid_sample``'s normalised coordinates (float32) and ``valid`` ``[H, W]``, where the source
    lies inside the frame. Made once per camera (:func:`undistortion_grid`), applied to every frame
    by :func:`resample`."""

    def __init__(self, grid: torch.Tensor, valid: torch.Tensor) -> None:
        self.grid, self.valid = grid, valid


def undistortion_grid(size: tuple[int, int], intrinsics, dist, new_intrinsics=None) -> UndistortionGrid:
    """The :class:`UndistortionGrid` of frames of ``size`` (arguments as :func:`distortion_map`)."""
    H, W = size
    src = distortion_map((H, W), intrinsics, dist, new_intrinsics)
    # pixel centres at integer positions: normalised = (u + 0.5) / W * 2 - 1 (align_corners=False)
    grid = torch.stack([(src[..., 0] + 0.5) / W * 2 - 1, (src[..., 1] + 0.5) / H * 2 - 1], dim=-1)
    valid = (src[..., 0] >= -0.5) & (src[..., 0] <= W - 0.5) & (src[..., 1] >= -0.5) & (src[..., 1] <= H - 0.5)
    return UndistortionGrid(grid.to(torch.float32)[None], valid)


def pinhole_lens(size: tuple[int, int], intrinsics, dist) -> tuple[torch.Tensor, UndistortionGrid]:
    """The camera a distorting lens's frames are undistorted into, and the grid that does it: the
    pinhole of the same principal point and the widest view whose every pixel is seen
    (:func:`inner_intrinsics`), so no frame gets an empty border."""
    pinhole = inner_intrinsics(size, intrinsics, dist)
    return pinhole, undistortion_grid(size, intrinsics, dist, pinhole)


def resample(image: torch.Tensor, grid: UndistortionGrid, mode: str = "bilinear") -> torch.Tensor:
    """``[C, H, W]`` or ``[B, C, H, W]`` resampled by ``grid`` (float32; 0 where the source lies outside)."""
    if mode not in ("bilinear", "nearest"):
        raise ValueError(f"mode: expected 'bilinear' or 'nearest', got {mode!r}")
    batch = image if image.dim() == 4 else image[None]
    if tuple(batch.shape[-2:]) != tuple(grid.valid.shape):
        raise ValueError(f"image: expected the grid's size {tuple(grid.valid.shape)}, got {tuple(batch.shape[-2:])}")
    g = grid.grid.expand(batch.shape[0], *grid.grid.shape[1:])
    out = F.grid_sample(batch.float(), g, mode=mode, padding_mode="zeros", align_corners=False)
    out = out * grid.valid.to(out.dtype)
    return out if image.dim() == 4 else out[0]
