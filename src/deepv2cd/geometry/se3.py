"""SE3 and SO3 in closed form: exponential and logarithm maps, inverse, adjoint.

Conventions (DESIGN.md section 2): a pose is a 4x4 world-to-camera matrix; a tangent vector is
``xi = [v, w]`` with the translation part ``v`` first and the rotation part ``w`` second; updates
act on the left, ``g <- se3_exp(xi) @ g``.

Small angles use Taylor series in ``theta**2`` (never ``theta`` itself), so the maps and their
gradients stay finite at the identity.
"""

from __future__ import annotations

import torch

from .._checks import check_shape
from ._precision import geometry_precision

# Below this squared angle the closed forms lose precision (catastrophic cancellation in
# 1 - cos and theta - sin); their 4-term Taylor series are exact to ~1e-14 there.
_SMALL_ANGLE_SQ = 1e-2


def skew(w: torch.Tensor) -> torch.Tensor:
    """Cross-product matrix ``[w]x`` with ``skew(w) @ x == cross(w, x)``.

    Args:
        w: ``[..., 3]``.

    Returns:
        ``[..., 3, 3]``.

    Example:
        >>> skew(torch.tensor([0.0, 0.0, 1.0]))[0, 1]
        tensor(-1.)
    """
    check_shape("w", w, ["...", 3])
    x, y, z = w.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(*w.shape[:-1], 3, 3)


def _vee(m: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`skew` applied to the antisymmetric part of ``m``."""
    return 0.5 * torch.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], dim=-1
    )


def _exp_coefficients(theta_sq: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``A = sin t / t``, ``B = (1 - cos t) / t^2``, ``C = (t - sin t) / t^3`` for ``t^2 = theta_sq``."""
    small = theta_sq < _SMALL_ANGLE_SQ
    x = theta_sq
    a_small = 1 - x / 6 * (1 - x / 20 * (1 - x / 42))
    b_small = 0.5 * (1 - x / 12 * (1 - x / 30 * (1 - x / 56)))
    c_small = (1 - x / 20 * (1 - x / 42 * (1 - x / 72))) / 6
    x_safe = torch.where(small, torch.ones_like(x), x)
    t = x_safe.sqrt()
    s, half = torch.sin(t), torch.sin(0.5 * t)
    a_big = s / t
    b_big = 2 * half * half / x_safe  # 1 - cos t = 2 sin^2(t/2), no cancellation
    c_big = (t - s) / (x_safe * t)
    return (
        torch.where(small, a_small, a_big),
        torch.where(small, b_small, b_big),
        torch.where(small, c_small, c_big),
    )


@geometry_precision
def so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Rotation matrix of the axis-angle vector ``w`` (Rodrigues' formula).

    Args:
        w: ``[..., 3]``.

    Returns:
        ``[..., 3, 3]``.
    """
    check_shape("w", w, ["...", 3])
    a, b, _ = _exp_coefficients((w * w).sum(-1))
    W = skew(w)
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand_as(W)
    return eye + a[..., None, None] * W + b[..., None, None] * (W @ W)


@geometry_precision
def so3_log(R: torch.Tensor) -> torch.Tensor:
    """Axis-angle vector of a rotation matrix, the inverse of :func:`so3_exp` for angles in [0, pi].

    Three regimes: a Taylor series near the identity, ``atan2`` in the middle, and the symmetric
    part of ``R`` near pi, where the antisymmetric part no longer carries the axis.

    Args:
        R: ``[..., 3, 3]``.

    Returns:
        ``[..., 3]``.
    """
    check_shape("R", R, ["...", 3, 3])
    s = _vee(R)  # sin(theta) * axis
    cos = ((R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1) * 0.5).clamp(-1.0, 1.0)
    sin_sq = (s * s).sum(-1)

    # near the identity: theta / sin(theta) as a series in sin^2 (asin(u) / u)
    small = (sin_sq < _SMALL_ANGLE_SQ) & (cos > 0)
    y = sin_sq
    factor_small = 1 + y * (1 / 6 + y * (3 / 40 + y * (5 / 112 + y * 35 / 1152)))

    sin_safe = torch.where(small, torch.ones_like(sin_sq), sin_sq).sqrt()
    theta = torch.atan2(sin_safe, cos)
    factor_mid = theta / sin_safe
    w_mid = torch.where(small, factor_small, factor_mid)[..., None] * s

    # near pi: (R + R^T)/2 - cos I = (1 - cos) n n^T; take the column of the largest diagonal entry
    near_pi = cos < -0.9
    eye = torch.eye(3, dtype=R.dtype, device=R.device)
    sym = 0.5 * (R + R.transpose(-1, -2)) - cos[..., None, None] * eye
    one_minus_cos = torch.where(near_pi, 1 - cos, torch.ones_like(cos))
    diag = torch.diagonal(sym, dim1=-2, dim2=-1)
    k = diag.argmax(-1)
    col = torch.gather(sym, -1, k[..., None, None].expand(*sym.shape[:-1], 1))[..., 0]
    dk = torch.gather(diag, -1, k[..., None])[..., 0]
    denom = torch.where(near_pi, (one_minus_cos * dk).clamp_min(1e-30), torch.ones_like(dk)).sqrt()
    axis = col / denom[..., None]
    sign = torch.where((axis * s).sum(-1) < 0, -torch.ones_like(cos), torch.ones_like(cos))
    sin_pi = torch.where(near_pi, sin_sq, torch.ones_like(sin_sq)).clamp_min(1e-30).sqrt()
    theta_pi = torch.atan2(sin_pi, cos)
    w_pi = (sign * theta_pi)[..., None] * axis

    return torch.where(near_pi[..., None], w_pi, w_mid)


@geometry_precision
def se3_exp(xi: torch.Tensor) -> torch.Tensor:
    """Exponential map from the tangent vector ``xi = [v, w]`` to a 4x4 rigid transform.

    ``exp([v, w]) = [[R, V v], [0, 1]]`` with ``R = so3_exp(w)`` and
    ``V = I + B [w]x + C [w]x^2`` (see :func:`_exp_coefficients`).

    Args:
        xi: ``[..., 6]``, translation part first.

    Returns:
        ``[..., 4, 4]``.

    Example:
        >>> T = se3_exp(torch.tensor([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
        >>> T[:3, 3]
        tensor([1., 0., 0.])
    """
    check_shape("xi", xi, ["...", 6])
    v, w = xi[..., :3], xi[..., 3:]
    a, b, c = _exp_coefficients((w * w).sum(-1))
    W = skew(w)
    W2 = W @ W
    eye = torch.eye(3, dtype=xi.dtype, device=xi.device).expand_as(W)
    R = eye + a[..., None, None] * W + b[..., None, None] * W2
    V = eye + b[..., None, None] * W + c[..., None, None] * W2
    t = (V @ v[..., None])[..., 0]
    return _assemble(R, t)


@geometry_precision
def se3_log(T: torch.Tensor) -> torch.Tensor:
    """Logarithm map of a 4x4 rigid transform, the inverse of :func:`se3_exp`.

    Args:
        T: ``[..., 4, 4]``; the last row is ignored.

    Returns:
        ``[..., 6]`` = ``[v, w]``.
    """
    check_shape("T", T, ["...", 4, 4])
    R, t = T[..., :3, :3], T[..., :3, 3]
    w = so3_log(R)
    theta_sq = (w * w).sum(-1)
    a, b, _ = _exp_coefficients(theta_sq)
    # V^-1 = I - W/2 + D W^2 with D = (1 - A / (2B)) / theta^2
    small = theta_sq < _SMALL_ANGLE_SQ
    x = theta_sq
    d_small = 1 / 12 + x / 720 + x * x / 30240 + x * x * x / 1209600
    x_safe = torch.where(small, torch.ones_like(x), x)
    d_big = (1 - a / (2 * b)) / x_safe
    d = torch.where(small, d_small, d_big)
    W = skew(w)
    eye = torch.eye(3, dtype=T.dtype, device=T.device).expand_as(W)
    V_inv = eye - 0.5 * W + d[..., None, None] * (W @ W)
    v = (V_inv @ t[..., None])[..., 0]
    return torch.cat([v, w], dim=-1)


def _assemble(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    bottom = torch.zeros(*R.shape[:-2], 1, 4, dtype=R.dtype, device=R.device)
    bottom[..., 0, 3] = 1
    return torch.cat([torch.cat([R, t[..., None]], dim=-1), bottom], dim=-2)


@geometry_precision
def se3_inverse(T: torch.Tensor) -> torch.Tensor:
    """Inverse of a rigid transform, ``[[R^T, -R^T t], [0, 1]]`` (exact, no general matrix inverse).

    Args:
        T: ``[..., 4, 4]``.

    Returns:
        ``[..., 4, 4]``.
    """
    check_shape("T", T, ["...", 4, 4])
    Rt = T[..., :3, :3].transpose(-1, -2)
    return _assemble(Rt, -(Rt @ T[..., :3, 3:])[..., 0])


@geometry_precision
def se3_compose(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """``A @ B`` for rigid transforms (apply ``B`` first), with broadcasting."""
    check_shape("A", A, ["...", 4, 4])
    check_shape("B", B, ["...", 4, 4])
    return A @ B


@geometry_precision
def se3_midpoint(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """The rigid transform halfway between two estimates of one motion: the rotation halfway along
    the geodesic from ``A``'s to ``B``'s, ``R_A exp(log(R_A^T R_B) / 2)``, and the mean translation.

    Args:
        A, B: ``[..., 4, 4]``, with broadcasting.

    Returns:
        ``[..., 4, 4]``.

    Example:
        >>> turn = se3_exp(torch.tensor([0.0, 0.0, 2.0, 0.0, 0.0, 0.4], dtype=torch.float64))
        >>> mid = se3_midpoint(torch.eye(4, dtype=torch.float64), turn)
        >>> round(float(so3_log(mid[:3, :3])[2]), 6), round(float(mid[2, 3]), 6)   # half the angle, half the move
        (0.2, 1.0)
    """
    check_shape("A", A, ["...", 4, 4])
    check_shape("B", B, ["...", 4, 4])
    RA, RB = A[..., :3, :3], B[..., :3, :3]
    half = so3_exp(0.5 * so3_log(RA.transpose(-1, -2) @ RB))
    return _assemble(RA @ half, 0.5 * (A[..., :3, 3] + B[..., :3, 3]))


@geometry_precision
def relative_pose(g_i: torch.Tensor, g_j: torch.Tensor) -> torch.Tensor:
    """The motion from view i to view j, ``g_ij = g_j @ inv(g_i)`` (DESIGN.md section 2).

    Args:
        g_i: ``[..., 4, 4]`` world-to-camera pose of view i.
        g_j: ``[..., 4, 4]`` world-to-camera pose of view j.

    Returns:
        ``[..., 4, 4]``; ``g_ij @ X_i`` is the point in camera j.
    """
    return se3_compose(g_j, se3_inverse(g_i))


@geometry_precision
def se3_adjoint(T: torch.Tensor) -> torch.Tensor:
    """Adjoint of a rigid transform for ``[v, w]`` tangents: ``T exp(xi) T^-1 = exp(Adj(T) xi)``.

    ``Adj(T) = [[R, [t]x R], [0, R]]``.

    Args:
        T: ``[..., 4, 4]``.

    Returns:
        ``[..., 6, 6]``.
    """
    check_shape("T", T, ["...", 4, 4])
    R, t = T[..., :3, :3], T[..., :3, 3]
    top = torch.cat([R, skew(t) @ R], dim=-1)
    bottom = torch.cat([torch.zeros_like(R), R], dim=-1)
    return torch.cat([top, bottom], dim=-2)


def rotation_angle(T: torch.Tensor) -> torch.Tensor:
    """Geodesic rotation angle (radians) of the rotation part of ``T`` ``[..., 4, 4]`` -> ``[...]``."""
    R = T[..., :3, :3]
    cos = ((R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1) * 0.5).clamp(-1.0, 1.0)
    sin = _vee(R).norm(dim=-1)
    return torch.atan2(sin, cos)
