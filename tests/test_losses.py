"""Each loss against a value computed by hand or by an independent formula."""

import math

import pytest
import torch

from deepv2cd import losses as L
from deepv2cd.geometry import frame_graph, se3_exp


def test_depth_l1_hand_value():
    pred = torch.tensor([[[1.0, 2.0], [3.0, 4.0]]])
    gt = torch.tensor([[[2.0, 0.0], [1.0, 4.5]]])
    assert L.depth_l1(pred, gt).item() == pytest.approx((1 + 2 + 0.5) / 3)
    assert L.depth_l1(pred, torch.zeros_like(gt)).item() == 0.0


def test_smoothness_hand_value():
    z = torch.tensor([[[0.0, 1.0, 3.0], [0.0, 2.0, 3.0]]])
    # dx: [1, 2], [2, 1] -> mean 1.5 ; dy: [0, 1, 0] -> mean 1/3
    assert L.smoothness(z).item() == pytest.approx(1.5 + 1 / 3)
    mask = torch.tensor([[[True, True, False], [True, True, False]]])
    # dx pairs fully in the mask: (0,1) rows -> |1|, |2| -> 1.5; dy columns 0, 1 -> 0, 1 -> 0.5
    assert L.smoothness(z, mask).item() == pytest.approx(1.5 + 0.5)


def test_edge_aware_smoothness_hand_value():
    z = torch.tensor([[[0.0, 2.0], [0.0, 2.0]]])
    img = torch.zeros(1, 3, 2, 2)
    img[0, :, :, 1] = 255.0  # a full-contrast vertical edge: the depth step across it costs exp(-1)
    assert L.edge_aware_smoothness(z, img).item() == pytest.approx(2 * math.exp(-1))
    flat = torch.zeros(1, 3, 2, 2)
    assert L.edge_aware_smoothness(z, flat).item() == pytest.approx(2.0)
    mask = torch.tensor([[[True, False], [True, False]]])
    assert L.edge_aware_smoothness(z, img, mask).item() == pytest.approx(0.0)


def test_target_distribution_is_a_softmax_of_distances():
    hyp = torch.tensor([1.0, 2.0, 3.0])
    gt = torch.full((1, 1, 1), 2.0)
    sigma = torch.full((1, 1, 1), 0.5)
    p = L.target_distribution(hyp, gt, sigma)[0, :, 0, 0]
    e = torch.tensor([math.exp(-2), 1.0, math.exp(-2)])
    assert torch.allclose(p, e / e.sum())


def _focal_by_hand(logits, hyp, gt, sigma, delta, form):
    p = torch.softmax(logits, 0)
    t = torch.softmax(-(hyp - gt).abs() / sigma, 0)
    w = (1 - t).clamp_min(1e-3) ** (-delta)
    if form == "acfnet":
        return -(w * t * torch.log(p)).sum()
    return -(w * p * torch.log(t)).sum()


@pytest.mark.parametrize("form", ["acfnet", "typeset"])
def test_focal_loss_hand_value_and_gradient_reaches_sigma(form):
    logits = torch.tensor([0.5, 1.5, -0.2, 0.1]).view(1, 4, 1, 1)
    hyp = torch.tensor([1.0, 2.0, 3.0, 4.0])
    gt = torch.full((1, 1, 1), 2.3)
    sigma = torch.full((1, 1, 1), 0.8, requires_grad=True)
    value = L.depth_focal_loss(logits, hyp, gt, sigma, form=form)
    ref = _focal_by_hand(logits.flatten(), hyp, 2.3, 0.8, 2.0, form)
    assert value.item() == pytest.approx(ref.item(), rel=1e-6)
    value.backward()
    assert sigma.grad is not None and sigma.grad.abs().item() > 0


def test_focal_loss_ignores_pixels_without_ground_truth():
    logits = torch.randn(1, 4, 1, 2)
    hyp = torch.tensor([1.0, 2.0, 3.0, 4.0])
    gt = torch.tensor([[[2.0, 0.0]]])
    sigma = torch.ones(1, 1, 2)
    full = L.depth_focal_loss(logits, hyp, gt, sigma)
    only = L.depth_focal_loss(logits[..., :1], hyp, gt[..., :1], sigma[..., :1])
    assert full.item() == pytest.approx(only.item())


def test_flow_loss_of_a_pure_x_translation():
    # the flow difference of an x translation t is fx * t / Z at every pixel (x only)
    B, H, W = 1, 6, 8
    K = torch.tensor([[10.0, 10.0, 3.5, 2.5]])
    depth = torch.full((B, H, W), 5.0)
    gt = torch.eye(4).repeat(B, 2, 1, 1)
    pred = gt.clone()
    pred[0, 1, 0, 3] = 0.5
    ii, jj = frame_graph(2)
    value = L.flow_loss(pred, gt, depth, K, ii, jj)
    assert value.item() == pytest.approx(10 * 0.5 / 5 / 2)  # mean over both coordinates
    pred[0, 1, 0, 3] = 1000.0
    assert L.flow_loss(pred, gt, depth, K, ii, jj).item() == pytest.approx(100 / 2)  # clipped


def test_target_loss_of_a_pure_x_translation():
    # the true target of an x translation t is the pixel shifted by fx * t / Z along u
    B, H, W = 1, 6, 8
    K = torch.tensor([[10.0, 10.0, 3.5, 2.5]])
    depth = torch.full((B, H, W), 5.0)
    gt = torch.eye(4).repeat(B, 2, 1, 1)
    gt[0, 1, 0, 3] = 0.5
    ii, jj = frame_graph(2)
    v, u = torch.meshgrid(torch.arange(H, dtype=torch.float32), torch.arange(W, dtype=torch.float32), indexing="ij")
    grid = torch.stack([u, v], dim=-1)[None, None]  # [1, 1, H, W, 2]
    # targets that stay at the pixel: off by 10 * 0.5 / 5 = 1 px in u, 0 in v
    assert L.target_loss(grid, gt, depth, K, ii, jj).item() == pytest.approx(1.0 / 2)
    exact = grid + torch.tensor([1.0, 0.0])
    assert L.target_loss(exact, gt, depth, K, ii, jj).item() == pytest.approx(0.0, abs=1e-6)
    assert L.target_loss(grid + 1000.0, gt, depth, K, ii, jj).item() == pytest.approx(100.0)  # clipped
    # pixels without depth do not count
    holes = depth.clone()
    holes[:, :3] = 0
    off = exact.clone()
    off[:, :, :3] += 7.0
    assert L.target_loss(off, gt, holes, K, ii, jj).item() == pytest.approx(0.0, abs=1e-6)


def test_se3_loss_hand_value():
    gt = torch.eye(4).repeat(1, 2, 1, 1)
    pred = gt.clone()
    pred[0, 1] = se3_exp(torch.tensor([0.3, 0.4, 0.0, 0.0, 0.0, 0.2]))
    t = pred[0, 1, :3, 3].norm().item()
    assert L.se3_loss(pred, gt).item() == pytest.approx(t + 0.2, rel=1e-5)
    assert L.se3_loss(pred, gt, beta=0.0).item() == pytest.approx(t, rel=1e-5)


def test_photometric_error_zero_for_equal_images_and_l1_part():
    img = torch.rand(1, 3, 8, 8) * 255
    assert L.photometric_error(img, img).abs().max().item() < 1e-6
    shifted = img + 25.5  # SSIM is nearly unchanged by a constant offset, the L1 part is 0.1
    err = L.photometric_error(img, shifted, alpha=0.0)
    assert torch.allclose(err, torch.full_like(err, 0.1), atol=1e-5)


def test_photometric_minimum_fusion():
    target = torch.zeros(1, 3, 4, 4)
    a = torch.zeros(1, 3, 4, 4)
    a[..., :2] = 255.0
    b = torch.zeros(1, 3, 4, 4)
    b[..., 2:] = 255.0
    valid = torch.ones(1, 4, 4, dtype=torch.bool)
    # each pixel is matched perfectly by one of the two views: the minimum is the L1 part of zero
    assert L.photometric_loss(target, [a, b], [valid, valid], alpha=0.0).item() == pytest.approx(0.0)
    assert L.photometric_loss(target, [a], [valid], alpha=0.0).item() == pytest.approx(0.5)
    with pytest.raises(ValueError):
        L.photometric_loss(target, [a], [])


def test_confidence_regularizer_pushes_top_k():
    logits = torch.zeros(1, 1, 4, 4, 2, requires_grad=True)
    value = L.confidence_regularizer(logits, k=3)
    assert value.item() == pytest.approx(math.log(2))
    value.backward()
    assert (logits.grad <= 0).all() and (logits.grad < 0).sum() == 6


def test_residual_loss_hand_value():
    r = torch.tensor([3.0, -200.0]).view(1, 1, 1, 1, 2)
    w = torch.tensor([0.5, 1.0]).view(1, 1, 1, 1, 2)
    assert L.residual_loss(r, w).item() == pytest.approx((0.5 * 9 + 1.0 * 100**2) / 2)


def test_sequence_weighting():
    assert L.sequence_weights(4) == [0.125, 0.25, 0.5, 1.0]
    losses = [torch.tensor(1.0), torch.tensor(2.0), torch.tensor(4.0)]
    assert L.sequence_loss(losses).item() == pytest.approx(0.25 + 1.0 + 4.0)


def test_fill_depth_interpolates_holes_from_neighbours():
    d = torch.zeros(1, 5, 5)
    d[0, 2, 2] = 4.0
    d[0, 0, 0] = 2.0
    filled = L.fill_depth(d)
    assert (filled > 0).all()
    assert filled[0, 2, 2] == 4.0 and filled[0, 0, 0] == 2.0
    assert filled[0, 2, 3] == 4.0  # the only valid neighbour
    assert filled[0, 1, 1] == pytest.approx(3.0)  # mean of its two valid neighbours
    empty = L.fill_depth(torch.zeros(1, 3, 3), far=8.0)
    assert torch.equal(empty, torch.full((1, 3, 3), 8.0))
