"""Differentiable damped Gauss-Newton pose update over a pose graph (DeepV2D's Flow-SE3 layer).

Each edge ``e = (i, j)`` of the graph carries, for every pixel ``x`` of frame i, a target position
``t_e(x)`` in frame j and a 2-channel weight ``w_e(x)``. The step minimises

    E(xi) = sum_e sum_x || t_e(x) - Psi(exp(xi_j) g_j g_i^-1 exp(-xi_i), x, Z_i(x)) ||^2_{w_e(x)}

linearised at ``xi = 0`` and solves, in float64,

    (J^T W J + lambda_ep I + lambda_lm diag(J^T W J)) xi = J^T W r          (DESIGN.md 4.2)

then applies ``g_k <- exp(xi_k) g_k`` to every free pose. For a point ``X_j = g_ij X_i`` in frame j,
the left perturbation of ``g_j`` moves it by ``[I | -[X_j]x] xi_j``, so

    J_j = J_proj(X_j) [I | -[X_j]x],      J_i = -J_j Adj(g_ij).

Modes: **keyframe** (edges ``0 -> j``, the keyframe pose held fixed) and **global** (all pairs
``i != j``, one pose held fixed to remove the gauge freedom).
"""

from __future__ import annotations

import torch

from .._checks import check_intrinsics, check_shape
from ._precision import geometry_precision
from .camera import MIN_DEPTH, backproject, project, transform_points
from .se3 import se3_adjoint, se3_exp, se3_inverse

LAMBDA_EP = 100.0
LAMBDA_LM = 1e-4


def frame_graph(num_frames: int, mode: str = "keyframe", device=None) -> tuple[torch.Tensor, torch.Tensor]:
    """Edges ``(ii, jj)`` of the pose graph.

    Args:
        num_frames: N >= 2.
        mode: ``"keyframe"`` (``0 -> j`` for j = 1..N-1) or ``"global"`` (every ordered pair i != j).

    Returns:
        Two ``[E]`` long tensors.

    Example:
        >>> frame_graph(3)
        (tensor([0, 0]), tensor([1, 2]))
    """
    if num_frames < 2:
        raise ValueError(f"num_frames: a pose graph needs at least 2 frames, got {num_frames}")
    if mode == "keyframe":
        jj = torch.arange(1, num_frames, device=device)
        return torch.zeros_like(jj), jj
    if mode == "global":
        ii, jj = torch.meshgrid(
            torch.arange(num_frames, device=device), torch.arange(num_frames, device=device), indexing="ij"
        )
        off = ii != jj
        return ii[off], jj[off]
    raise ValueError(f"mode: expected 'keyframe' or 'global', got {mode!r}")


def projection_jacobian(points: torch.Tensor, intrinsics: torch.Tensor) -> torch.Tensor:
    """Jacobian of ``pi`` at ``points``: ``[[fx/Z, 0, -fx X/Z^2], [0, fy/Z, -fy Y/Z^2]]``.

    Args:
        points: ``[B, ..., 3]``; intrinsics: ``[B, 4]``.

    Returns:
        ``[B, ..., 2, 3]``.
    """
    K = intrinsics.to(points.dtype).reshape(points.shape[0], *([1] * (points.dim() - 2)), 4)
    fx, fy = K[..., 0], K[..., 1]
    X, Y, Z = points.unbind(-1)
    inv_z = 1.0 / Z.clamp_min(MIN_DEPTH)
    o = torch.zeros_like(X)
    row_u = torch.stack([fx * inv_z, o, -fx * X * inv_z * inv_z], dim=-1)
    row_v = torch.stack([o, fy * inv_z, -fy * Y * inv_z * inv_z], dim=-1)
    return torch.stack([row_u, row_v], dim=-2)


def point_jacobians(points: torch.Tensor, intrinsics: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Rows ``(J_u, J_v)`` of ``J = J_proj(X) [I | -[X]x]``, the pixel motion under ``exp(xi) X``.

    Written out (``x = X/Z``, ``y = Y/Z``): ``J_u = [fx/Z, 0, -fx x/Z, -fx x y, fx (1 + x^2), -fx y]``,
    ``J_v = [0, fy/Z, -fy y/Z, -fy (1 + y^2), fy x y, fy x]``; the same as
    ``projection_jacobian(X) @ [I | -[X]x]`` without the per-pixel matrix products.

    Args:
        points: ``[n, P, 3]``; intrinsics: ``[n, 4]``.

    Returns:
        Two ``[n, P, 6]`` tensors.
    """
    fx, fy = intrinsics[:, 0, None], intrinsics[:, 1, None]
    X, Y, Z = points.unbind(-1)
    inv_z = 1.0 / Z.clamp_min(MIN_DEPTH)
    x, y = X * inv_z, Y * inv_z
    zero = torch.zeros_like(x)
    ju = torch.stack([fx * inv_z, zero, -fx * x * inv_z, -fx * x * y, fx * (1 + x * x), -fx * y], dim=-1)
    jv = torch.stack([zero, fy * inv_z, -fy * y * inv_z, -fy * (1 + y * y), fy * x * y, fy * x], dim=-1)
    return ju, jv


def _edge_normal_equations(poses, depth, targets, weights, intrinsics, ii, jj):
    """Per-edge sums ``A_e = sum J_j^T W J_j`` [B, E, 6, 6], ``c_e = sum J_j^T W r`` [B, E, 6] and ``g_ij``."""
    B, E, H, W, _ = targets.shape
    Z_i = depth[:, ii] if depth.dim() == 4 else depth[:, None].expand(B, E, H, W)
    g_ij = poses[:, jj] @ se3_inverse(poses[:, ii])  # [B, E, 4, 4]

    # float64 from here: the normal equations sum tens of thousands of pixels
    K = intrinsics.double().repeat_interleave(E, 0)
    X_i = backproject(Z_i.reshape(B * E, H, W).double(), K)
    X_j = transform_points(g_ij.reshape(B * E, 4, 4).double(), X_i)
    uv, in_front = project(X_j, K, return_valid=True)
    valid = (in_front & (Z_i.reshape(B * E, H, W) > 0)).reshape(B * E, H * W)

    w = weights.reshape(B * E, H * W, 2).double() * valid[..., None]
    r = targets.reshape(B * E, H * W, 2).double() - uv.reshape(B * E, H * W, 2)
    r = torch.where(valid[..., None], r, torch.zeros_like(r))

    ju, jv = point_jacobians(X_j.reshape(B * E, H * W, 3), K)
    J = torch.cat([ju, jv], dim=1)  # [n, 2P, 6]: u rows, then v rows
    Jw = J * torch.cat([w[..., 0], w[..., 1]], dim=1)[..., None]
    A = (Jw.transpose(1, 2) @ J).reshape(B, E, 6, 6)
    c = (Jw.transpose(1, 2) @ torch.cat([r[..., 0], r[..., 1]], dim=1)[..., None]).reshape(B, E, 6)
    return A, c, g_ij


def _damped_solve(H: torch.Tensor, b: torch.Tensor, lambda_ep: float, lambda_lm: float, clip: float) -> torch.Tensor:
    """``(H + lambda_ep I + lambda_lm diag(H)) xi = b`` for ``[.., n, n]``, NaN-guarded and clipped."""
    eye = torch.eye(H.shape[-1], dtype=H.dtype, device=H.device)
    damped = H + lambda_ep * eye + lambda_lm * torch.diag_embed(torch.diagonal(H, dim1=-2, dim2=-1))
    xi = torch.linalg.solve(damped, b[..., None])[..., 0]
    return torch.where(torch.isfinite(xi), xi, torch.zeros_like(xi)).clamp(-clip, clip)


@geometry_precision
def gauss_newton_step(
    poses: torch.Tensor,
    depth: torch.Tensor,
    targets: torch.Tensor,
    weights: torch.Tensor,
    intrinsics: torch.Tensor,
    ii: torch.Tensor,
    jj: torch.Tensor,
    fixed: int = 0,
    lambda_ep: float = LAMBDA_EP,
    lambda_lm: float = LAMBDA_LM,
    clip: float = 1.0,
) -> torch.Tensor:
    """One damped Gauss-Newton step on the poses of a pose graph.

    Args:
        poses: ``[B, N, 4, 4]`` world-to-camera poses (current estimate).
        depth: ``[B, H, W]`` keyframe depth (every ``ii`` must be 0) or ``[B, N, H, W]`` per frame.
        targets: ``[B, E, H, W, 2]`` target pixel of each pixel of frame ``ii[e]`` in frame ``jj[e]``.
        weights: ``[B, E, H, W, 2]`` non-negative per-pixel, per-coordinate weights.
        intrinsics: ``[B, 4]`` at the resolution of ``depth``.
        ii, jj: ``[E]`` edge endpoints (see :func:`frame_graph`).
        fixed: index of the pose held fixed (the gauge).
        lambda_ep, lambda_lm: damping, ``lambda_ep I + lambda_lm diag(H)``.
        clip: the update is clipped element-wise to ``[-clip, clip]``.

    Returns:
        ``[B, N, 4, 4]`` updated poses (``poses[:, fixed]`` unchanged), differentiable w.r.t.
        ``targets``, ``weights``, ``depth`` and ``poses``.
    """
    check_shape("poses", poses, ["B", "N", 4, 4])
    B, N = poses.shape[:2]
    check_shape("targets", targets, [B, "E", "H", "W", 2])
    E, H, W = targets.shape[1:4]
    check_shape("weights", weights, [B, E, H, W, 2])
    check_shape("ii", ii, [E])
    check_shape("jj", jj, [E])
    check_intrinsics("intrinsics", intrinsics)
    check_shape("intrinsics", intrinsics, [B, 4])
    # the graph is a few edges: checked in Python, one host copy instead of a reduction per test
    edges = list(zip(ii.tolist(), jj.tolist()))
    if depth.dim() == 3:
        check_shape("depth", depth, [B, H, W])
        if any(i != 0 for i, _ in edges):
            raise ValueError("depth: a single keyframe depth [B, H, W] needs every edge to start at frame 0")
    else:
        check_shape("depth", depth, [B, N, H, W])
    if not 0 <= fixed < N:
        raise ValueError(f"fixed: expected a frame index in [0, {N}), got {fixed}")
    if any(not (0 <= i < N and 0 <= j < N) or i == j for i, j in edges):
        raise ValueError(f"ii, jj: edges must join two different frames of the {N} given")

    A, c, g_ij = _edge_normal_equations(poses, depth, targets, weights, intrinsics, ii, jj)
    free_list = [k for k in range(N) if k != fixed]
    free = torch.tensor(free_list, device=A.device)
    F_ = len(free_list)

    if edges == [(fixed, k) for k in free_list]:
        # keyframe graph (every edge leaves the fixed pose, one edge per free pose): the system is
        # block diagonal, one 6 x 6 solve per edge, exactly the full solve's answer
        xi = _damped_solve(A, c, lambda_ep, lambda_lm, clip).to(poses.dtype)  # [B, E = F, 6]
    else:
        adj = se3_adjoint(g_ij.double())
        adj_t = adj.transpose(-1, -2)
        # scatter the edge blocks into the [N, N] block matrix (index_put keeps autograd)
        Hm = torch.zeros(N, N, B, 6, 6, dtype=A.dtype, device=A.device)
        bv = torch.zeros(N, B, 6, dtype=A.dtype, device=A.device)
        At, ct = A.transpose(0, 1), c.transpose(0, 1)  # [E, B, ...]
        adj_e, adj_te = adj.transpose(0, 1), adj_t.transpose(0, 1)
        Hm = Hm.index_put((jj, jj), At, accumulate=True)
        Hm = Hm.index_put((ii, ii), adj_te @ At @ adj_e, accumulate=True)
        Hm = Hm.index_put((ii, jj), -adj_te @ At, accumulate=True)
        Hm = Hm.index_put((jj, ii), -At @ adj_e, accumulate=True)
        bv = bv.index_put((jj,), ct, accumulate=True)
        bv = bv.index_put((ii,), -(adj_te @ ct[..., None])[..., 0], accumulate=True)

        Hf = Hm[free][:, free].permute(2, 0, 3, 1, 4).reshape(B, 6 * F_, 6 * F_)
        bf = bv[free].permute(1, 0, 2).reshape(B, 6 * F_)
        xi = _damped_solve(Hf, bf, lambda_ep, lambda_lm, clip).reshape(B, F_, 6).to(poses.dtype)

    update = torch.eye(4, dtype=poses.dtype, device=poses.device).repeat(B, N, 1, 1)
    update = update.index_put((torch.arange(B)[:, None], free[None]), se3_exp(xi))
    return update @ poses


@geometry_precision
def pose_update(
    poses: torch.Tensor,
    depth: torch.Tensor,
    targets: torch.Tensor,
    weights: torch.Tensor,
    intrinsics: torch.Tensor,
    mode: str = "keyframe",
    steps: int = 1,
    fixed: int = 0,
    lambda_ep: float = LAMBDA_EP,
    lambda_lm: float = LAMBDA_LM,
) -> torch.Tensor:
    """``steps`` Gauss-Newton steps over the graph of :func:`frame_graph` ``(N, mode)``.

    ``targets`` and ``weights`` are ``[B, E, H, W, 2]`` in the edge order of :func:`frame_graph`;
    ``depth`` is ``[B, H, W]`` (keyframe mode) or ``[B, N, H, W]`` (global mode).

    Example:
        >>> poses = torch.eye(4).repeat(1, 2, 1, 1)
        >>> depth = torch.full((1, 8, 8), 5.0)
        >>> K = torch.tensor([[8.0, 8.0, 3.5, 3.5]])
        >>> from deepv2cd.geometry import reproject
        >>> targets = reproject(depth, poses[:, 1], K)[:, None]
        >>> out = pose_update(poses, depth, targets, torch.ones_like(targets), K)
        >>> torch.allclose(out, poses)
        True
    """
    check_shape("poses", poses, ["B", "N", 4, 4])
    ii, jj = frame_graph(poses.shape[1], mode, device=poses.device)
    for _ in range(steps):
        poses = gauss_newton_step(
            poses, depth, targets, weights, intrinsics, ii, jj, fixed, lambda_ep=lambda_ep, lambda_lm=lambda_lm
        )
    return poses
