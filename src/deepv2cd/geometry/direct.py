"""Direct photometric pose refinement: the neighbours' poses fitted to the keyframe's grey levels.

Given the keyframe depth ``Z``, each neighbour's motion ``g_0j`` is refined so that the neighbour,
warped into the keyframe through that depth, matches it:

    E_j(xi) = sum_x rho( I_j(Psi(exp(xi) g_0j, x, Z(x))) - I_0(x) )

with ``rho`` Tukey's biweight (moving objects and occlusions beyond its cut-off pull with no
force; the Huber function, a bounded force, as an option), solved
coarse to fine on an image pyramid by Levenberg-Marquardt steps on the linearisation

    r(xi) ~ r + J xi,    J = [dI_j/du, dI_j/dv] J_pix(X_j),    (J^T W J + lambda diag) xi = -J^T W r

(the classical direct image alignment of LSD-SLAM and DSO). Each neighbour also gets an affine
brightness change, ``r = I_j(...) - (1 + a) I_0 - b``, solved with the pose under a weak Gaussian
prior on ``(a, b)`` (DSO's exposure model): cameras adjust their exposure from frame to frame, and
an unmodelled change of a few per cent pulls the pose. A step is kept only when it lowers the
robust cost, and a neighbour whose refined pose explains the frames worse at the input size than
the pose given keeps the pose given.

Why: the learned Flow-SE3 updates correct the pose network's poses by a few tenths of a pixel at
the network's resolution; on real video the remaining misalignment is often a pixel or more (about
half a degree at 192 pixels across a KITTI frame). The grey levels themselves pin it down to a
fraction of that (``predict`` aligns the frames at up to ``refinement_scale`` times the network's
size, :mod:`deepv2cd.models.refinement`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from kornia.color import rgb_to_grayscale
from kornia.filters import spatial_gradient

from .._checks import check_intrinsics, check_shape
from .camera import MIN_DEPTH, backproject, project, resize_intrinsics, transform_points
from .se3 import se3_exp, se3_inverse
from .warp import sample


@dataclass(frozen=True)
class PhotometricRefinement:
    """Settings of :func:`refine_poses_photometric`.

    Attributes:
        levels: pyramid levels (each half the size of the one above; the finest is the input).
        iterations: Levenberg-Marquardt iterations per level.
        huber: Huber threshold in grey levels (0-255), the norm when ``tukey`` is None: residuals
            above it count linearly. 16 iterations and 3 grey levels against 8 and 10 on the 16
            validation clips of SynthDrive and of SynthRoom: rotation error 0.103 -> 0.084 and
            1.39 -> 1.25 degrees, translation direction 1.73 -> 1.39 and 45.6 -> 39.8 degrees.
        tukey: cut-off in grey levels of Tukey's biweight, the default norm: residuals beyond it
            (a person walking, a car passing, an occlusion) pull with no force at all, where
            Huber's keep a constant one. From the sigma-weighted Huber alignment, 18 on the 16
            validation clips: SynthDrive rotation 0.068 -> 0.060 degrees, translation direction
            0.77 -> 0.64, SynthRoom rotation 1.11 -> 0.97 (3-frame clips 1.63 -> 1.28); a cut-off
            of 9 did better indoors (0.89, 1.14) but worse on SynthDrive's translation (1.03).
            None: the Huber norm.
        damping: initial Levenberg-Marquardt damping (relative to the diagonal).
        min_pixels: an edge with fewer valid pixels at a level keeps its pose there.
        brightness: solve an affine brightness change ``(1 + a) I + b`` of each neighbour against
            the keyframe with its pose. Real video's auto exposure changes between frames; with the
            neighbours' levels scaled by up to +-8 % (`benchmarks/pose_refinement.py`, 16
            validation clips, the Huber norm) the rotation error without it grows from 0.084 to
            0.121 degrees on SynthDrive and from 1.25 to 3.52 on SynthRoom (worse than no
            refinement, 2.34); with it, 0.083 and 1.35.
        brightness_prior: standard deviations ``(of a, of b in grey levels)`` of a Gaussian prior
            that keeps ``(a, b)`` near zero unless the pixels ask for more (``None``: no prior).
            Without it the two unknowns absorb residuals of a poor depth where the exposure is
            fixed (SynthRoom's rotation error 1.25 -> 1.34 degrees); with (0.1, 10) it stays 1.25.
    """

    levels: int = 3
    iterations: int = 16
    huber: float = 3.0
    damping: float = 1e-3
    min_pixels: int = 200
    brightness: bool = True
    brightness_prior: tuple[float, float] | None = (0.1, 10.0)
    tukey: float | None = 18.0

    def __post_init__(self) -> None:
        if self.levels < 1 or self.iterations < 1:
            raise ValueError(f"levels and iterations: expected >= 1, got {self.levels} and {self.iterations}")
        if not self.huber > 0 or not self.damping > 0:
            raise ValueError(f"huber and damping: expected > 0, got {self.huber} and {self.damping}")
        if self.tukey is not None and not self.tukey > 0:
            raise ValueError(f"tukey: expected None or a cut-off > 0, got {self.tukey}")
        if self.brightness_prior is not None and not (
                len(self.brightness_prior) == 2 and all(v > 0 for v in self.brightness_prior)):
            raise ValueError(f"brightness_prior: expected None or two standard deviations > 0, "
                             f"got {self.brightness_prior}")


def grey(images: torch.Tensor) -> torch.Tensor:
    """``[..., 3, H, W]`` RGB -> ``[..., H, W]`` luma (kornia's ITU-R 601 weights), in the input's range."""
    return rgb_to_grayscale(images)[..., 0, :, :]


def _downsample_depth(depth: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Resize ``[n, H, W]`` depth by averaging inverse depth (a far background does not swallow edges)."""
    if tuple(depth.shape[-2:]) == size:
        return depth
    valid = (depth > 0).to(depth.dtype)
    inv = torch.where(depth > 0, 1.0 / depth.clamp_min(1e-6), torch.zeros_like(depth))
    inv = F.interpolate(inv[:, None], size=size, mode="area")[:, 0]
    share = F.interpolate(valid[:, None], size=size, mode="area")[:, 0]
    ok = share > 0.5
    return torch.where(ok, share / inv.clamp_min(1e-9), torch.zeros_like(inv))


def _prior(settings: PhotometricRefinement) -> tuple[float, float] | None:
    """The brightness prior's standard deviations, None where there is no prior or no brightness model."""
    return settings.brightness_prior if settings.brightness else None


def _prior_cost(ab, prior):
    """The brightness prior's share of the per-pixel cost, ``0.5 ((a / s_a)^2 + (b / s_b)^2)``."""
    if prior is None:
        return torch.zeros_like(ab[:, 0])
    return 0.5 * ((ab[:, 0] / prior[0]) ** 2 + (ab[:, 1] / prior[1]) ** 2)


def _residuals(I_0, stacked, points_0, T, ab, K, settings: PhotometricRefinement, pixel_weights=None):
    """Residuals, robust weights, sampled gradients, points and costs of ``n`` edges at one level.

    ``stacked [n, 3, H, W]`` is each neighbour's grey image and its two gradients, sampled together.

    ``ab [n, 2]`` is each edge's brightness change: the keyframe's grey level ``I`` is compared as
    ``(1 + a) I + b``; ``settings`` give the robust norm and the brightness prior.
    ``pixel_weights [n, h, w]`` (mean 1) weigh the keyframe's pixels; the cost is the weighted mean
    of the robust norm over the valid pixels.
    """
    X_j = transform_points(T.to(points_0.dtype), points_0)
    ab = ab.to(I_0.dtype)
    uv, in_front = project(X_j, K, return_valid=True)
    samples, inside = sample(stacked, uv, return_valid=True)
    valid = in_front & inside & (points_0[..., 2] > 0)
    r = samples[:, 0] - (1 + ab[:, 0, None, None]) * I_0 - ab[:, 1, None, None]
    a = r.abs()
    c = valid if pixel_weights is None else valid * pixel_weights
    huber, tukey = settings.huber, settings.tukey
    if tukey is not None:  # Tukey's biweight: residuals beyond the cut-off pull with no force at all
        u2 = (a / tukey).clamp(max=1.0) ** 2
        w = (1 - u2) ** 2 * c
        rho = (tukey * tukey / 6) * (1 - (1 - u2) ** 3) * c
    else:
        w = torch.where(a <= huber, torch.ones_like(a), huber / a.clamp_min(1e-12)) * c
        rho = torch.where(a <= huber, 0.5 * r * r, huber * (a - 0.5 * huber)) * c
    count = valid.flatten(1).sum(1)
    cost = rho.flatten(1).sum(1) / c.flatten(1).sum(1).clamp_min(1e-9) + _prior_cost(ab, _prior(settings))
    return r, w, samples[:, 1:], X_j, valid, count, cost


def _finest_cost(I_0, I_j, Z, K, T, ab, settings: PhotometricRefinement, pixel_weights=None):
    """The robust cost at the input size."""
    no_grads = torch.zeros_like(I_j)[:, None].expand(-1, 2, -1, -1)
    stacked = torch.cat([I_j[:, None], no_grads], dim=1)
    return _residuals(I_0, stacked, backproject(Z, K), T, ab, K, settings, pixel_weights)[-1]


def photometric_jacobian(points: torch.Tensor, grads: torch.Tensor, intrinsics: torch.Tensor,
                         out: torch.Tensor | None = None) -> torch.Tensor:
    """``dI/du J_u + dI/dv J_v``: the grey level's derivative under ``exp(xi) X``, ``xi = [v, w]``.

    With ``(J_u, J_v)`` of :func:`~deepv2cd.geometry.solver.point_jacobians`, written out per
    column (``a = g_u f_x / Z``, ``b = g_v f_y / Z``, ``x = X / Z``, ``y = Y / Z``):
    ``[a, b, -(a x + b y), -a x y - b (1 + y^2), a (1 + x^2) + b x y, -a y + b x]`` (the last three
    times Z), without the two per-pixel ``[6]`` rows and their sum.

    Args:
        points: ``[n, P, 3]`` in the neighbour's camera; grads: ``[n, P, 2]`` ``(dI/du, dI/dv)``;
        intrinsics: ``[n, 4]``; out: an ``[n, P, >= 6]`` buffer whose first six columns are written.

    Returns:
        ``[n, P, 6]`` (or ``out``).
    """
    fx, fy = intrinsics[:, 0, None], intrinsics[:, 1, None]
    X, Y, Z = points.unbind(-1)
    inv_z = 1.0 / Z.clamp_min(MIN_DEPTH)  # as point_jacobians
    x, y = X * inv_z, Y * inv_z
    gu, gv = grads[..., 0] * fx, grads[..., 1] * fy  # the gradient times the focal length
    a, b = gu * inv_z, gv * inv_z
    if out is None:
        out = points.new_empty(*points.shape[:-1], 6)
    out[..., 0] = a
    out[..., 1] = b
    out[..., 2] = -(a * x + b * y)
    out[..., 3] = -(gu * x * y + gv * (1 + y * y))
    out[..., 4] = gu * (1 + x * x) + gv * x * y
    out[..., 5] = gv * x - gu * y
    return out


def uncertainty_weights(uncertainty: torch.Tensor) -> torch.Tensor:
    """Per-pixel weights for :func:`refine_poses_photometric` from a per-pixel uncertainty.

    ``w = 1 / (1 + q^2)`` with ``q = u / median(u)`` per image: a pixel as uncertain as the
    image's median counts half, one twice as uncertain a fifth. A pixel whose depth is wrong
    (an occlusion edge, a moving car, a textureless wall) pulls the pose towards its own error;
    the uncertainty of the depth says which those are. Scale-free, so sigma in any unit, sigma over
    depth or the entropy of the depth distribution all serve.

    Args:
        uncertainty: ``[B, H, W]``, >= 0 (larger: less certain).

    Returns:
        ``[B, H, W]`` weights in (0, 1].

    Example:
        >>> uncertainty_weights(torch.tensor([[[1.0, 1.0, 2.0]]]))
        tensor([[[0.5000, 0.5000, 0.2000]]])
    """
    check_shape("uncertainty", uncertainty, ["B", "H", "W"])
    if not torch.isfinite(uncertainty).all() or (uncertainty < 0).any():
        raise ValueError("uncertainty: expected finite values >= 0")
    median = uncertainty.flatten(1).median(1).values.clamp_min(1e-12)
    q = uncertainty / median[:, None, None]
    return 1.0 / (1.0 + q * q)


def refine_poses_photometric(
    images: torch.Tensor,
    depth: torch.Tensor,
    poses: torch.Tensor,
    intrinsics: torch.Tensor,
    settings: PhotometricRefinement = PhotometricRefinement(),
    weights: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Refine every neighbour's pose against the keyframe by direct photometric alignment.

    The keyframe (frame 0) and its depth are held fixed; each neighbour j's motion
    ``g_0j = g_j inv(g_0)`` is refined on its own, and the refined poses are ``g_0j' g_0``.

    Args:
        images: ``[B, N, 3, H, W]`` in [0, 255], keyframe first.
        depth: ``[B, H, W]`` keyframe depth (any unit; the poses' translations are in the same unit).
        poses: ``[B, N, 4, 4]`` world-to-camera poses, the starting point.
        intrinsics: ``[B, 4]`` for the images' size.
        settings: :class:`PhotometricRefinement`.
        weights: ``[B, H, W]`` weights >= 0 of the keyframe's pixels (:func:`uncertainty_weights`
            of the depth's uncertainty), rescaled to mean 1 per image; None: every pixel alike.
            On SynthDrive's validation clips weighting by ``uncertainty_weights(sigma / depth)``
            of ``deepv2cd-driving`` brings the rotation error from 0.085 to 0.068 degrees and the
            translation direction from 1.41 to 0.77 (the Huber norm); on SynthRoom's 1.25 to 1.11.

    Returns:
        ``(poses [B, N, 4, 4], info)``: the refined poses and, per edge ``[B, N - 1]``, the robust
        cost at the input size before (``cost_before``) and after (``cost_after``), and
        ``brightness [B, N - 1, 2]``, the ``(a, b)`` found (zero with ``brightness`` off).

    Example:
        >>> images = torch.rand(1, 2, 3, 24, 32) * 255
        >>> poses = torch.eye(4).expand(1, 2, 4, 4)
        >>> out, info = refine_poses_photometric(images, torch.full((1, 24, 32), 5.0), poses,
        ...                                      torch.tensor([[30.0, 30, 15.5, 11.5]]))
        >>> bool((info["cost_after"] <= info["cost_before"]).all())
        True
    """
    check_shape("images", images, ["B", "N", 3, "H", "W"])
    B, N, _, H, W = images.shape
    if N < 2:
        raise ValueError(f"images: pose refinement needs a keyframe and at least one neighbour, got N = {N}")
    check_shape("depth", depth, [B, H, W])
    check_shape("poses", poses, [B, N, 4, 4])
    check_intrinsics("intrinsics", intrinsics)
    check_shape("intrinsics", intrinsics, [B, 4])

    # the pixels in float32 (sampling, residuals, Jacobians: the bulk of the work); the poses, the
    # brightness unknowns and the 8 x 8 normal equations in float64
    px, dt = torch.float32, torch.float64
    E = N - 1
    g = grey(images.to(px))  # [B, N, H, W]
    I_0 = g[:, :1].expand(B, E, H, W).reshape(B * E, H, W)
    I_j = g[:, 1:].reshape(B * E, H, W)
    Z = depth.to(px)[:, None].expand(B, E, H, W).reshape(B * E, H, W)
    K = intrinsics.to(px)[:, None].expand(B, E, 4).reshape(B * E, 4)
    g0 = poses[:, :1].to(dt)
    T = (poses[:, 1:].to(dt) @ se3_inverse(g0)).reshape(B * E, 4, 4)

    sizes = [(H, W)]
    for _ in range(settings.levels - 1):
        h, w = sizes[-1]
        if min(h, w) < 16:
            break
        sizes.append((h // 2, w // 2))
    dim = 8 if settings.brightness else 6  # the pose, then the brightness change (a, b)
    # the costs are means over pixels and the normal equations sums: the prior enters them per pixel
    prior = _prior(settings)
    eye = torch.eye(dim, dtype=dt, device=images.device)
    if prior is not None:
        inv_var = torch.tensor([1 / prior[0] ** 2, 1 / prior[1] ** 2], dtype=dt, device=images.device)
    T0 = T
    ab = torch.zeros(B * E, 2, dtype=dt, device=images.device)
    weight_map = None
    if weights is not None:
        check_shape("weights", weights, [B, H, W])
        if not torch.isfinite(weights).all() or (weights < 0).any() or not (weights.flatten(1).sum(1) > 0).all():
            raise ValueError("weights: expected finite values >= 0, not all zero in an image")
        # mean 1, so that the brightness prior weighs as much against the pixels as without weights
        weight_map = weights.to(px) / weights.to(px).flatten(1).mean(1)[:, None, None]
        weight_map = weight_map[:, None].expand(B, E, H, W).reshape(B * E, H, W)
    cost_before = _finest_cost(I_0, I_j, Z, K, T, ab, settings, weight_map)
    for size in reversed(sizes):
        if size == (H, W):
            I0_l, Ij_l, Z_l, K_l, weights_l = I_0, I_j, Z, K, weight_map
        else:
            I0_l = F.interpolate(I_0[:, None], size=size, mode="area")[:, 0]
            Ij_l = F.interpolate(I_j[:, None], size=size, mode="area")[:, 0]
            Z_l = _downsample_depth(Z, size)
            weights_l = None if weight_map is None else F.interpolate(weight_map[:, None], size=size, mode="area")[:, 0]
            K_l = resize_intrinsics(K, (H, W), size)
        # central differences (I(u+1) - I(u-1)) / 2, [n, 2, h, w]: d/du then d/dv
        grads = spatial_gradient(Ij_l[:, None], mode="diff", order=1, normalized=True)[:, 0]
        stacked = torch.cat([Ij_l[:, None], grads], dim=1)  # [n, 3, h, w]: sampled together
        points_0 = backproject(Z_l, K_l)
        # [n, P, dim + 1]: the Jacobian, then the residual, so that one product gives J^T W [J | r]
        J = points_0.new_empty(B * E, size[0] * size[1], dim + 1)
        if settings.brightness:  # dr/da = -I_0, dr/db = -1
            J[..., 6] = -I0_l.reshape(B * E, -1)
            J[..., 7] = -1.0
        lam = torch.full((B * E,), settings.damping, dtype=dt, device=images.device)
        current = _residuals(I0_l, stacked, points_0, T, ab, K_l, settings, weights_l)
        usable = current[5] >= settings.min_pixels
        for _ in range(settings.iterations):
            r, w, gj, X_j, _, count, cost = current
            photometric_jacobian(X_j.reshape(B * E, -1, 3), gj.flatten(2).transpose(1, 2), K_l, out=J)
            J[..., dim] = r.reshape(B * E, -1)
            JtWJr = ((J[..., :dim] * w.reshape(B * E, -1, 1)).transpose(1, 2) @ J).to(dt)  # [n, dim, dim + 1]
            Hm, rhs = JtWJr[..., :dim], JtWJr[..., dim]
            if prior is not None:  # the prior's Gauss-Newton terms
                Hm = Hm + torch.diag_embed(F.pad(count[:, None] * inv_var, (6, 0)))
                rhs = rhs + F.pad(count[:, None] * ab * inv_var, (6, 0))
            diag = torch.diagonal(Hm, dim1=1, dim2=2)
            # Levenberg-Marquardt damping of the diagonal, plus a tiny ridge for textureless edges
            ridge = 1e-9 * diag.mean(1).clamp_min(1)
            A = Hm + lam[:, None, None] * torch.diag_embed(diag) + ridge[:, None, None] * eye
            step = -torch.linalg.solve(A, rhs[..., None])[..., 0]
            step = torch.where(usable[:, None] & torch.isfinite(step).all(1, keepdim=True), step,
                               torch.zeros_like(step))
            T_try = se3_exp(step[:, :6]) @ T
            ab_try = ab + step[:, 6:] if settings.brightness else ab
            trial = _residuals(I0_l, stacked, points_0, T_try, ab_try, K_l, settings, weights_l)
            # a step is kept where it lowers the robust cost over a comparable set of pixels
            better = (trial[-1] < cost) & (trial[5] >= 0.5 * count) & usable
            T = torch.where(better[:, None, None], T_try, T)
            ab = torch.where(better[:, None], ab_try, ab)
            lam = torch.where(better, lam * 0.5, lam * 10.0).clamp(1e-6, 1e6)
            current = tuple(torch.where(_expand(better, t), t, c) for t, c in zip(trial, current))
    # the coarse levels minimise their own costs: a neighbour that ends worse off at the input
    # size than it started keeps the pose it was given
    cost_after = _finest_cost(I_0, I_j, Z, K, T, ab, settings, weight_map)
    worse = ~(cost_after <= cost_before)
    T = torch.where(worse[:, None, None], T0, T)
    ab = torch.where(worse[:, None], torch.zeros_like(ab), ab)
    cost_after = torch.where(worse, cost_before, cost_after)
    refined = (T.reshape(B, E, 4, 4) @ g0).to(poses.dtype)
    out = torch.cat([poses[:, :1], refined], dim=1)
    info = {"cost_before": cost_before.reshape(B, E).float(), "cost_after": cost_after.reshape(B, E).float(),
            "brightness": ab.reshape(B, E, 2).float()}
    return out, info


def _expand(mask: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    return mask.reshape(mask.shape[0], *([1] * (like.dim() - 1)))
