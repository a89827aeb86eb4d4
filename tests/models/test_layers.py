"""Heads and layers against closed forms and PyTorch references."""

import math

import pytest
import torch
import torch.nn.functional as F

from deepv2cd.models import ModelConfig, depth_hypotheses, entropy, sigma_from_confidence, soft_argmax
from deepv2cd.models.cost_volume import pairwise_cost_volume
from deepv2cd.models.heads import DepthHead, UncertaintyHead
from deepv2cd.models.layers import Conv3d, Hourglass
from deepv2cd.models.motion import downsample_depth


def test_soft_argmax_of_a_one_hot_volume_is_that_hypothesis():
    cfg = ModelConfig.preset("paper")
    z = depth_hypotheses(cfg.min_depth, cfg.max_depth, cfg.depth_bins) * cfg.depth_scale
    D = z.numel()
    logits = torch.full((1, D, D, 1), -1e4)
    for d in range(D):
        logits[0, d, d, 0] = 0.0  # pixel d puts all its mass on hypothesis d
    depth = soft_argmax(logits, z)
    assert torch.allclose(depth[0, :, 0], z, atol=1e-6)
    assert math.isclose(float(z[0]), 0.1, rel_tol=1e-6) and math.isclose(float(z[-1]), 8.0, rel_tol=1e-6)
    assert torch.allclose(entropy(logits), torch.zeros(1, D, 1), atol=1e-6)


def test_soft_argmax_is_the_expectation():
    z = torch.tensor([1.0, 2.0, 4.0])
    logits = torch.log(torch.tensor([0.2, 0.3, 0.5])).view(1, 3, 1, 1)
    assert torch.allclose(soft_argmax(logits, z), torch.tensor(0.2 + 0.6 + 2.0), atol=1e-6)


@pytest.mark.parametrize("D", [2, 8, 32])
def test_entropy_of_a_uniform_volume_is_log_d(D):
    logits = torch.randn(2, 1, 3, 4).expand(2, D, 3, 4)  # equal logits per pixel
    assert torch.allclose(entropy(logits), torch.full((2, 3, 4), math.log(D)), atol=1e-5)


def test_entropy_matches_the_definition():
    logits = torch.randn(1, 5, 2, 2)
    p = logits.softmax(1)
    assert torch.allclose(entropy(logits), -(p * p.log()).sum(1), atol=1e-6)


def test_sigma_range():
    f = torch.tensor([0.0, 0.5, 1.0])
    assert torch.allclose(sigma_from_confidence(f, 2.0, 0.25), torch.tensor([2.25, 1.25, 0.25]))


def test_heads_shapes_and_ranges():
    vol = torch.randn(2, 8, 4, 3, 5)
    logits = DepthHead(8, 8)(vol, (12, 20))
    assert logits.shape == (2, 4, 12, 20)
    f = UncertaintyHead(8, 8, layers=4)(vol, (12, 20))
    assert f.shape == (2, 12, 20) and bool(((f >= 0) & (f <= 1)).all())
    assert len(UncertaintyHead(8, 8, layers=4).convs) == 4


@pytest.mark.parametrize("shape", [(1, 8, 8, 4, 6), (1, 3, 5, 7, 2), (2, 4, 4, 4, 4)])
def test_conv3d_cpu_path_equals_pytorch(shape):
    conv = Conv3d(shape[1], 6, 3, padding=1)
    x = torch.randn(*shape, requires_grad=True)
    y = conv(x)
    ref = F.conv3d(x, conv.weight, conv.bias, padding=1)
    assert torch.allclose(y, ref, atol=1e-5)
    g = torch.randn_like(y)
    gx, gw = torch.autograd.grad(y, (x, conv.weight), g)
    rx, rw = torch.autograd.grad(ref, (x, conv.weight), g)
    assert torch.allclose(gx, rx, atol=1e-4) and torch.allclose(gw, rw, atol=1e-4)


@pytest.mark.parametrize("dims, shape", [(2, (1, 8, 12, 20)), (3, (1, 8, 8, 12, 20)), (2, (1, 8, 11, 13))])
def test_hourglass_keeps_shape(dims, shape):
    hg = Hourglass(8, levels=2, expand=4, dims=dims, norm="batch")
    assert hg(torch.randn(*shape)).shape == shape


def test_cost_volume_samples_the_right_pixels():
    # features equal to the x coordinate: a pure sideways camera shift t moves keyframe pixel u to
    # u + f t / z in frame j, so the sampled feature is u + f t / z for every plane z
    B, N, h, w = 1, 2, 6, 10
    u = torch.arange(w, dtype=torch.float32).expand(h, w)
    feats = u.expand(B, N, 1, h, w).clone()
    K = torch.tensor([[8.0, 8.0, 4.5, 2.5]])
    poses = torch.eye(4).repeat(1, 2, 1, 1)
    poses[0, 1, 0, 3] = -0.5  # camera j sits 0.5 to the right: points move left, u_j = u - f * 0.5 / z
    z = torch.tensor([2.0, 4.0])
    vol = pairwise_cost_volume(feats, poses, K, z)
    for d in range(2):
        expected = u - 8.0 * 0.5 / z[d]
        inside = expected >= 0
        assert torch.allclose(vol[0, 0, 1, d][inside], expected[inside], atol=1e-5)
        assert torch.all(vol[0, 0, 1, d][expected < -1] == 0)
    assert torch.equal(vol[0, 0, 0, 0], u)


def test_downsample_depth_is_the_block_mean():
    d = torch.arange(64.0).view(1, 8, 8)
    low = downsample_depth(d)
    assert low.shape == (1, 2, 2) and low[0, 0, 0] == d[0, :4, :4].mean()
