import math

import numpy as np
import pytest
import torch
from kornia.geometry.liegroup import Se3

from deepv2cd.geometry import (
    rotation_angle,
    se3_adjoint,
    se3_exp,
    se3_inverse,
    se3_log,
    se3_midpoint,
    skew,
    so3_exp,
)


def _random_xi(n, angle, dtype=torch.float64, gen=None):
    axis = torch.randn(n, 3, dtype=dtype, generator=gen)
    axis = axis / axis.norm(dim=-1, keepdim=True)
    return torch.cat([torch.randn(n, 3, dtype=dtype, generator=gen), axis * angle], dim=-1)


def _twist(xi):
    M = torch.zeros(*xi.shape[:-1], 4, 4, dtype=xi.dtype)
    M[..., :3, :3] = skew(xi[..., 3:])
    M[..., :3, 3] = xi[..., :3]
    return M


ANGLES = [1e-9, 1e-7, 1e-5, 1e-3, 0.05, 0.0999, 0.1001, 0.5, 1.0, 2.0, 2.6, 2.7, 3.0, 3.1]


@pytest.mark.parametrize("angle", ANGLES)
def test_log_inverts_exp(angle):
    xi = _random_xi(16, angle)
    assert torch.allclose(se3_log(se3_exp(xi)), xi, atol=1e-6, rtol=0)


@pytest.mark.parametrize("angle", ANGLES)
def test_exp_is_the_matrix_exponential_of_the_twist(angle):
    xi = _random_xi(16, angle)
    assert torch.allclose(se3_exp(xi), torch.linalg.matrix_exp(_twist(xi)), atol=1e-10, rtol=0)


@pytest.mark.parametrize("angle", [1e-6, 0.3, 2.0, 3.0])
def test_exp_and_log_agree_with_kornia(angle):
    xi = _random_xi(8, angle)
    ref = Se3.exp(xi).matrix()
    assert torch.allclose(se3_exp(xi), ref, atol=1e-6)
    assert torch.allclose(se3_log(ref), Se3.log(Se3.exp(xi)), atol=1e-6)


def test_exp_of_pure_translation_and_rotation():
    T = se3_exp(torch.tensor([1.0, 2.0, 3.0, 0, 0, 0], dtype=torch.float64))
    assert torch.allclose(T[:3, 3], torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64))
    R = so3_exp(torch.tensor([0.0, 0.0, math.pi / 2], dtype=torch.float64))
    # a quarter turn about z takes x to y
    assert torch.allclose(R @ torch.tensor([1.0, 0, 0], dtype=torch.float64),
                          torch.tensor([0.0, 1, 0], dtype=torch.float64), atol=1e-12)


def test_log_at_pi_gives_angle_pi():
    T = se3_exp(torch.tensor([0.0, 0, 0, 0, math.pi, 0], dtype=torch.float64))
    w = se3_log(T)[3:]
    assert abs(w.norm().item() - math.pi) < 1e-9
    assert abs(abs(w[1].item()) - math.pi) < 1e-9


def test_inverse_and_adjoint():
    xi = _random_xi(5, 1.2)
    T = se3_exp(xi)
    eye = torch.eye(4, dtype=torch.float64).expand(5, 4, 4)
    assert torch.allclose(se3_inverse(T) @ T, eye, atol=1e-12)
    # T exp(eta) T^-1 == exp(Adj(T) eta)
    eta = _random_xi(5, 0.4)
    lhs = T @ se3_exp(eta) @ se3_inverse(T)
    rhs = se3_exp((se3_adjoint(T) @ eta[..., None])[..., 0])
    assert torch.allclose(lhs, rhs, atol=1e-10)


def test_rotation_angle():
    xi = _random_xi(4, 0.7)
    assert torch.allclose(rotation_angle(se3_exp(xi)), torch.full((4,), 0.7, dtype=torch.float64))


@pytest.mark.parametrize("angle", [0.0, 1e-8, 0.7, 2.9])
def test_gradcheck_exp_log(angle):
    xi = _random_xi(2, angle).requires_grad_(True)
    if angle == 0.0:
        xi = torch.zeros(2, 6, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(se3_exp, (xi,))
    T = se3_exp(xi.detach()).requires_grad_(True)
    assert torch.autograd.gradcheck(se3_log, (T,))


def test_gradient_finite_at_identity():
    xi = torch.zeros(6, requires_grad=True)
    se3_log(se3_exp(xi)).sum().backward()
    assert torch.isfinite(xi.grad).all()
    assert torch.allclose(xi.grad, torch.ones(6))


def test_float32_roundtrip():
    xi = _random_xi(64, 0.3, dtype=torch.float32)
    assert torch.allclose(se3_log(se3_exp(xi)), xi, atol=1e-5)


def test_bad_shapes():
    with pytest.raises(ValueError, match=r"xi: expected shape \[\.\.\., 6\], got \[3, 5\]"):
        se3_exp(torch.zeros(3, 5))
    with pytest.raises(ValueError, match="T: expected shape"):
        se3_log(torch.zeros(3, 3))


def test_midpoint_is_scipy_slerp_halfway_and_the_mean_translation():
    from scipy.spatial.transform import Rotation, Slerp

    gen = torch.Generator().manual_seed(3)
    A, B = se3_exp(_random_xi(8, 1.0, gen=gen)), se3_exp(_random_xi(8, 1.0, gen=gen))
    mid = se3_midpoint(A, B)
    for a, b, m in zip(A.numpy(), B.numpy(), mid.numpy()):
        half = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([a[:3, :3], b[:3, :3]])))(0.5).as_matrix()
        np.testing.assert_allclose(m[:3, :3], half, atol=1e-10)
        np.testing.assert_allclose(m[:3, 3], (a[:3, 3] + b[:3, 3]) / 2, atol=1e-12)
    np.testing.assert_allclose(se3_midpoint(B, A).numpy(), mid.numpy(), atol=1e-10)  # either order
    np.testing.assert_allclose(se3_midpoint(A, A).numpy(), A.numpy(), atol=1e-12)
    with pytest.raises(ValueError, match="B"):
        se3_midpoint(A, B[..., :3, :])
