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


def _randomise_batch_norms(module: torch.nn.Module, gen: torch.Generator) -> None:
    """Running statistics and affine parameters far from the defaults, so a wrong fold shows."""
    for m in module.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            m.running_mean.copy_(torch.randn(m.num_features, generator=gen))
            m.running_var.copy_(torch.rand(m.num_features, generator=gen) * 3 + 0.2)
            if m.affine:
                m.weight.data.copy_(torch.randn(m.num_features, generator=gen))
                m.bias.data.copy_(torch.randn(m.num_features, generator=gen))


@pytest.mark.parametrize("norm", ["batch", "batch-shift", "group", "none"])
def test_eval_batch_norm_folding_gives_the_unfolded_outputs(norm):
    # no_grad in eval mode folds each batch norm that follows a convolution into it; with gradients
    # enabled the layers run unfolded, the reference
    gen = torch.Generator().manual_seed(3)
    hg = Hourglass(8, levels=2, expand=4, dims=3, norm=norm)
    with torch.no_grad():
        _randomise_batch_norms(hg, gen)
    hg.eval()
    x = torch.randn(1, 8, 4, 8, 8, generator=gen)
    reference = hg(x).detach()
    with torch.no_grad():
        folded = hg(x)
    torch.testing.assert_close(folded, reference, rtol=1e-5, atol=1e-5)


def test_folded_weights_follow_parameter_and_statistic_changes():
    gen = torch.Generator().manual_seed(4)
    hg = Hourglass(8, levels=1, expand=4, dims=3).eval()
    x = torch.randn(1, 8, 4, 8, 8, generator=gen)
    with torch.no_grad():
        before = hg(x)
        hg.res2.norm.running_var.mul_(4.0)  # the folded norm (res1's conv feeds it)
        hg.res1.conv.weight.mul_(0.5)
        after = hg(x)
    reference = hg(x).detach()  # unfolded
    assert not torch.allclose(before, after, atol=1e-3)
    torch.testing.assert_close(after, reference, rtol=1e-5, atol=1e-5)


def test_layers_made_under_inference_mode_fold_and_follow_changes():
    # a model built or loaded under torch.inference_mode has parameters without a version counter:
    # the fold must still run, give the unfolded outputs and see in-place changes
    gen = torch.Generator().manual_seed(6)
    x = torch.randn(1, 8, 4, 8, 8, generator=gen)
    with torch.inference_mode():
        torch.manual_seed(0)
        hg = Hourglass(8, levels=1, expand=4, dims=3).eval()
        _randomise_batch_norms(hg, gen)
        before = hg(x)
        hg.res1.conv.weight.mul_(0.5)
        after = hg(x)
    with torch.no_grad():
        torch.manual_seed(0)
        plain = Hourglass(8, levels=1, expand=4, dims=3).eval()
        plain.load_state_dict(hg.state_dict())
    reference = plain(x).detach()  # gradients on: the unfolded layers
    assert not torch.allclose(before, after, atol=1e-3)
    torch.testing.assert_close(after, reference, rtol=1e-5, atol=1e-5)


def test_folded_weights_under_bf16_autocast_match_the_unfolded_bf16_path():
    gen = torch.Generator().manual_seed(5)
    hg = Hourglass(16, levels=2, expand=8, dims=3)
    with torch.no_grad():
        _randomise_batch_norms(hg, gen)
    hg.eval()
    x = torch.randn(1, 16, 8, 16, 16, generator=gen).contiguous(memory_format=torch.channels_last_3d)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        reference = hg(x).detach().float()
        with torch.no_grad():
            folded = hg(x).float()
    exact = hg(x.float()).detach()
    # both within bf16 rounding of the fp32 result, and of each other
    scale = exact.abs().max()
    assert float((folded - exact).abs().max() / scale) < 0.03
    assert float((folded - reference).abs().max() / scale) < 0.03


def test_mean_over_pairs_is_the_mean_with_its_gradient_in_the_input_layout():
    from deepv2cd.models.depth import _mean_over_pairs

    gen = torch.Generator().manual_seed(6)
    B, E = 2, 3
    v = torch.randn(B * E, 4, 3, 5, 6, generator=gen, dtype=torch.float64)
    v = v.contiguous(memory_format=torch.channels_last_3d).requires_grad_()
    out = _mean_over_pairs(v, B, E)
    torch.testing.assert_close(out, v.unflatten(0, (B, E)).mean(1))
    assert torch.autograd.gradcheck(lambda x: _mean_over_pairs(x, B, E), (v,))
    upstream = torch.randn(out.shape, generator=gen, dtype=torch.float64)
    (grad,) = torch.autograd.grad(out, v, upstream)
    torch.testing.assert_close(grad, upstream.repeat_interleave(E, dim=0) / E)
    assert grad.is_contiguous(memory_format=torch.channels_last_3d)


def test_grad_in_layout_keeps_values_and_returns_channels_last_gradients():
    from deepv2cd.models.layers import grad_in_layout

    gen = torch.Generator().manual_seed(7)
    x = torch.randn(1, 4, 4, 6, 6, generator=gen).contiguous(memory_format=torch.channels_last_3d)
    grads = {}
    for name, guard in [("plain", lambda t: t), ("guarded", grad_in_layout)]:
        leaf = x.clone().requires_grad_()
        inner = leaf * 2.0  # not a leaf: its gradient is what the layer before it would receive
        inner.register_hook(lambda g, name=name: grads.__setitem__(name, g))
        guard(inner)[:, 0].square().sum().backward()  # a slice's backward: a default-layout gradient
    assert not grads["plain"].is_contiguous(memory_format=torch.channels_last_3d)
    assert grads["guarded"].is_contiguous(memory_format=torch.channels_last_3d)
    torch.testing.assert_close(grads["guarded"], grads["plain"])
    plain = torch.randn(1, 4, 4, 6, 6, generator=gen)
    assert grad_in_layout(plain) is plain  # default layout (the fp32 path): untouched
