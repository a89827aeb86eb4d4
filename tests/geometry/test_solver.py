"""Gauss-Newton pose update: recovers known poses from targets made by the true geometry."""

import pytest
import torch

from deepv2cd.geometry import (
    frame_graph,
    gauss_newton_step,
    pose_update,
    projection_jacobian,
    relative_pose,
    reproject,
    se3_exp,
    se3_inverse,
    se3_log,
)

H, W = 24, 32
K = torch.tensor([[30.0, 30.0, 15.5, 11.5]], dtype=torch.float64)


def _scene(N, dtype=torch.float64, seed=0):
    gen = torch.Generator().manual_seed(seed)
    depth = 2.0 + 3.0 * torch.rand(1, N, H, W, generator=gen, dtype=dtype)
    poses = torch.eye(4, dtype=dtype).repeat(1, N, 1, 1)
    for j in range(1, N):
        xi = torch.tensor([0.1 * j, -0.05, 0.3 * j, 0.02, 0.04 * j, -0.01], dtype=dtype)
        poses[0, j] = se3_exp(xi)
    return depth, poses


def _targets(depth, poses, ii, jj):
    """Each edge's target: the true reprojection of frame ii's pixels into frame jj."""
    return torch.stack(
        [reproject(depth[:, i], relative_pose(poses[:, i], poses[:, j]), K) for i, j in zip(ii.tolist(), jj.tolist())],
        dim=1,
    )


def _perturb(poses, frames, rot=0.1, trans=0.5, seed=1):
    gen = torch.Generator().manual_seed(seed)
    out = poses.clone()
    for j in frames:
        d = torch.randn(6, generator=gen, dtype=poses.dtype)
        d = torch.cat([d[:3] / d[:3].norm() * trans, d[3:] / d[3:].norm() * rot])
        out[0, j] = se3_exp(d) @ poses[0, j]
    return out


def _pose_error(a, b):
    return se3_log(a @ se3_inverse(b)).abs().max().item()


def test_keyframe_mode_recovers_the_pose():
    depth, true = _scene(3)
    ii, jj = frame_graph(3)
    targets = _targets(depth, true, ii, jj)
    poses = _perturb(true, [1, 2])
    assert _pose_error(poses, true) > 0.09
    for _ in range(10):
        poses = pose_update(poses, depth[:, 0], targets, torch.ones_like(targets), K)
    assert _pose_error(poses, true) < 1e-4
    assert torch.equal(poses[0, 0], true[0, 0])  # the keyframe stays fixed


def test_zero_weights_on_half_the_pixels_still_converge():
    depth, true = _scene(2)
    ii, jj = frame_graph(2)
    targets = _targets(depth, true, ii, jj)
    weights = torch.ones_like(targets)
    weights[:, :, :, : W // 2] = 0
    # corrupt the ignored half: with zero weight it must not matter
    targets = targets.clone()
    targets[:, :, :, : W // 2] += 25.0
    poses = _perturb(true, [1])
    for _ in range(10):
        poses = pose_update(poses, depth[:, 0], targets, weights, K)
    assert _pose_error(poses, true) < 1e-4


def test_all_zero_weights_give_a_zero_update():
    depth, true = _scene(3)
    ii, jj = frame_graph(3)
    targets = _targets(depth, true, ii, jj)
    poses = _perturb(true, [1, 2])
    out = pose_update(poses, depth[:, 0], targets, torch.zeros_like(targets), K)
    assert torch.isfinite(out).all()
    assert torch.allclose(out, poses, atol=1e-12)


def test_nan_targets_never_reach_the_poses():
    depth, true = _scene(2)
    ii, jj = frame_graph(2)
    targets = _targets(depth, true, ii, jj)
    targets[0, 0, 3, 3, 0] = float("nan")
    out = pose_update(true, depth[:, 0], targets, torch.ones_like(targets), K)
    assert torch.isfinite(out).all()


def test_update_is_clipped():
    depth, true = _scene(2)
    ii, jj = frame_graph(2)
    targets = _targets(depth, true, ii, jj) + 400.0  # absurd targets ask for a huge step
    out = gauss_newton_step(true, depth[:, 0], targets, torch.ones_like(targets), K, ii, jj,
                            lambda_ep=0.0, lambda_lm=0.0)
    step = se3_log(out[:, 1] @ se3_inverse(true[:, 1]))
    assert step.abs().max() <= 1.0 + 1e-9


def test_global_mode_recovers_all_poses_up_to_the_gauge():
    N = 4
    depth, true = _scene(N)
    ii, jj = frame_graph(N, "global")
    assert len(ii) == N * (N - 1)
    targets = _targets(depth, true, ii, jj)
    poses = _perturb(true, [1, 2, 3], rot=0.05, trans=0.2)
    for _ in range(10):
        poses = pose_update(poses, depth, targets, torch.ones_like(targets), K, mode="global")
    # relative poses are what the data determine; pose 0 is the gauge and stays fixed
    for i in range(N):
        for j in range(N):
            if i != j:
                assert _pose_error(relative_pose(poses[:, i], poses[:, j]),
                                   relative_pose(true[:, i], true[:, j])) < 1e-4


def test_global_mode_with_another_gauge_frame():
    N = 3
    depth, true = _scene(N)
    ii, jj = frame_graph(N, "global")
    targets = _targets(depth, true, ii, jj)
    poses = _perturb(true, [0, 2], rot=0.05, trans=0.2)
    for _ in range(10):
        poses = pose_update(poses, depth, targets, torch.ones_like(targets), K, mode="global", fixed=1)
    assert torch.equal(poses[0, 1], true[0, 1])
    assert _pose_error(poses, true) < 1e-4


def test_projection_jacobian_matches_finite_differences():
    X = torch.tensor([[[0.3, -0.2, 2.5]]], dtype=torch.float64, requires_grad=True)
    from deepv2cd.geometry import project

    J_auto = torch.autograd.functional.jacobian(lambda p: project(p, K), X)[0, 0, :, 0, 0, :]
    assert torch.allclose(projection_jacobian(X.detach(), K)[0, 0], J_auto, atol=1e-10)


def test_step_is_differentiable_wrt_targets_and_weights():
    N = 2
    depth, true = _scene(N)
    depth = depth[:, :, ::4, ::4].contiguous()  # 6 x 8 keeps gradcheck fast
    Ks = torch.tensor([[7.5, 7.5, 3.5, 2.5]], dtype=torch.float64)
    ii, jj = frame_graph(N)
    targets = torch.stack([reproject(depth[:, 0], true[:, 1], Ks)], 1) + 0.3
    weights = torch.rand_like(targets) + 0.5
    poses = _perturb(true, [1], rot=0.02, trans=0.05)

    def f(t, w):
        return gauss_newton_step(poses, depth[:, 0], t, w, Ks, ii, jj, lambda_ep=1.0)[:, 1, :3, :]

    assert torch.autograd.gradcheck(f, (targets.requires_grad_(True), weights.requires_grad_(True)))


def test_gradients_finite_at_zero_update():
    depth, true = _scene(2, dtype=torch.float32)
    ii, jj = frame_graph(2)
    targets = _targets(depth.double(), true.double(), ii, jj).float().requires_grad_(True)
    weights = torch.ones_like(targets, requires_grad=True)
    out = pose_update(true, depth[:, 0], targets, weights, K.float())
    out.sum().backward()
    assert torch.isfinite(targets.grad).all() and torch.isfinite(weights.grad).all()
    assert targets.grad.abs().sum() > 0


def test_bad_inputs():
    depth, true = _scene(3)
    ii, jj = frame_graph(3)
    targets = _targets(depth, true, ii, jj)
    w = torch.ones_like(targets)
    with pytest.raises(ValueError, match="weights: expected shape"):
        gauss_newton_step(true, depth[:, 0], targets, w[..., :1], K, ii, jj)
    with pytest.raises(ValueError, match="depth: expected shape"):
        gauss_newton_step(true, depth[:, 0, :5], targets, w, K, ii, jj)
    with pytest.raises(ValueError, match="every edge to start at frame 0"):
        gauss_newton_step(true, depth[:, 0], targets, w, K, jj, ii)
    with pytest.raises(ValueError, match="num_frames"):
        frame_graph(1)
    with pytest.raises(ValueError, match="mode"):
        frame_graph(3, "chain")


def test_keyframe_block_solve_equals_the_full_system():
    """The per-edge 6 x 6 solves of a keyframe graph give the full 6(N-1) system's update."""
    torch.manual_seed(3)
    B, N, H, W = 2, 4, 6, 8
    xi = torch.randn(B, N, 6, dtype=torch.float64) * 0.05
    xi[:, 0] = 0
    poses = se3_exp(xi)
    depth = torch.rand(B, H, W, dtype=torch.float64) * 4 + 1
    K = torch.tensor([[8.0, 8.0, 3.5, 2.5]], dtype=torch.float64).repeat(B, 1)
    targets = torch.rand(B, N - 1, H, W, 2, dtype=torch.float64) * 8
    weights = torch.rand(B, N - 1, H, W, 2, dtype=torch.float64)
    ii, jj = frame_graph(N, "keyframe")
    fast = gauss_newton_step(poses, depth, targets, weights, K, ii, jj)
    # the same edges listed in another order take the general (scattered block matrix) path
    order = torch.tensor([2, 0, 1])
    full = gauss_newton_step(poses, depth, targets[:, order], weights[:, order], K, ii[order], jj[order])
    assert torch.allclose(fast, full, atol=1e-12)
    assert not torch.allclose(fast, poses, atol=1e-6)  # the step moved the poses
