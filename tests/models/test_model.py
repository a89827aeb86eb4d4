"""DeepV2cD end to end: shapes and units, keyframe handling, view-order invariance, input checks."""

import math

import numpy as np
import pytest
import torch

from deepv2cd.models import DeepV2cD, ModelConfig, scale_translation

K_TINY = [38.4, 38.4, 31.5, 15.5]


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return DeepV2cD(ModelConfig.preset("cpu").replace(height=32, width=64)).eval()


def _images(n, h=32, w=64, b=None):
    shape = (n, 3, h, w) if b is None else (b, n, 3, h, w)
    return torch.rand(*shape) * 255


@pytest.mark.parametrize("frames", [2, 3, 5])
@pytest.mark.parametrize("size, resize", [((32, 64), False), ((64, 96), False), ((40, 72), True)])
def test_predict_shapes_and_units(model, frames, size, resize):
    cfg = model.config
    H, W = size
    K = torch.tensor([0.6 * W, 0.6 * W, (W - 1) / 2, (H - 1) / 2])
    pred = model.predict(_images(frames, H, W, b=2), K, iterations=1, resize=resize)
    assert pred.depth.shape == pred.sigma.shape == pred.entropy.shape == pred.confidence.shape == (2, H, W)
    assert pred.poses.shape == (2, frames, 4, 4)
    # depth in metres: a convex combination of the hypotheses min_depth..max_depth
    assert pred.depth.min() >= cfg.min_depth - 1e-4 and pred.depth.max() <= cfg.max_depth + 1e-4
    lo, hi = cfg.sigma_eps / cfg.depth_scale, (cfg.sigma_scale + cfg.sigma_eps) / cfg.depth_scale
    assert pred.sigma.min() >= lo - 1e-4 and pred.sigma.max() <= hi + 1e-4
    assert pred.entropy.min() >= 0 and pred.entropy.max() <= math.log(cfg.depth_bins) + 1e-5
    assert pred.confidence.min() >= 0 and pred.confidence.max() <= 1
    assert torch.allclose(pred.poses[:, 0], torch.eye(4).expand(2, 4, 4), atol=1e-6)
    R = pred.poses[..., :3, :3]
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3).expand_as(R), atol=1e-4)


@pytest.mark.parametrize("frames", [2, 3, 5])
def test_forward_returns_every_intermediate_output(model, frames):
    cfg = model.config
    images = _images(frames, b=1)
    K = torch.tensor([K_TINY])
    out = model(images, K, iterations=2)
    assert len(out.motion) == len(out.depth) == 2
    assert len(out.depths) == 2 * cfg.hg3d_count and len(out.logits) == len(out.depths)
    assert all(d.shape == (1, 32, 64) for d in out.depths)
    assert all(lg.shape == (1, cfg.depth_bins, 32, 64) for lg in out.logits)
    assert len(out.pose_sets) == 2 * (1 + cfg.flow_updates)
    m = out.motion[0]
    E = frames - 1
    for name in ("flows", "weight_logits", "weights", "coords", "targets", "residuals"):
        items = getattr(m, name)
        assert len(items) == cfg.flow_updates and all(x.shape == (1, E, 8, 16, 2) for x in items), name
    assert all(v.shape == (1, E, 8, 16) and v.dtype == torch.bool for v in m.valid)
    assert torch.allclose(m.targets[0], m.coords[0] + m.flows[0])
    assert m.initialised and not out.motion[1].initialised
    # internal unit: the forward's depth is the prediction's depth times depth_scale
    pred = model.predict(images, K, iterations=2, precision="fp32")
    assert torch.allclose(pred.depth, out.final_depth / cfg.depth_scale, atol=1e-4)
    assert torch.allclose(pred.poses, out.poses_in_metres(out.final_poses), atol=1e-5)
    assert torch.allclose(pred.sigma, out.sigmas[-1] / cfg.depth_scale, atol=1e-4)


def test_depth_only_uses_the_given_poses_in_metres(model):
    images, K = _images(3, b=1), torch.tensor([K_TINY])
    poses = torch.eye(4).repeat(1, 3, 1, 1)
    poses[0, 1:, 2, 3] = torch.tensor([-1.0, -2.0])
    a = model.depth_only(images, poses, K).depth[0]
    b = model.depth.forward(images, scale_translation(poses, model.config.depth_scale), K)
    assert torch.allclose(a.depth, b.depth) and not torch.allclose(a.depth, model.depth_only(
        images, torch.eye(4).repeat(1, 3, 1, 1), K).depth[0].depth)


def test_keyframe_index_reorders_and_returns_poses_in_input_order(model):
    images = _images(4)
    K = torch.tensor(K_TINY)
    p2 = model.predict(images, K, iterations=1, keyframe=2)
    order = [2, 0, 1, 3]
    p0 = model.predict(images[order], K, iterations=1, keyframe=0)
    assert torch.allclose(p2.poses[0, 2], torch.eye(4), atol=1e-6)
    assert torch.allclose(p2.depth, p0.depth, atol=1e-5)
    assert torch.allclose(p2.poses[0, order], p0.poses[0], atol=1e-5)


def test_swapping_non_key_frames_leaves_depth_unchanged(model):
    images = _images(4, b=1)
    K = torch.tensor([K_TINY])
    poses = torch.eye(4).repeat(1, 4, 1, 1)
    poses[0, 1:, :3, 3] = torch.tensor([[0.1, 0.0, -0.8], [-0.05, 0.02, -1.6], [0.0, 0.0, -2.4]])
    perm = [0, 3, 1, 2]
    a = model.depth_only(images, poses, K).depth[0]
    b = model.depth_only(images[:, perm], poses[:, perm], K).depth[0]
    for x, y in zip(a.depths + [a.sigma, a.entropy], b.depths + [b.sigma, b.entropy]):
        assert torch.allclose(x, y, atol=1e-5)
    # the whole coupled inference too (pairwise pose init, keyframe pose graph, mean pooling)
    pa = model.predict(images, K, iterations=2, precision="fp32")
    pb = model.predict(images[:, perm], K, iterations=2, precision="fp32")
    assert torch.allclose(pa.depth, pb.depth, atol=1e-4)
    assert torch.allclose(pa.poses[:, perm], pb.poses, atol=1e-5)


def test_predict_accepts_numpy_channels_last_uint8_and_lists(model):
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, size=(3, 32, 64, 3), dtype=np.uint8)
    a = model.predict(frames, np.array(K_TINY), iterations=1)
    b = model.predict(torch.from_numpy(frames).permute(0, 3, 1, 2).float(), torch.tensor(K_TINY), iterations=1)
    c = model.predict(list(frames), K_TINY, iterations=1)
    d = model.predict(frames[None], [K_TINY], iterations=1)
    for p in (b, c, d):
        assert torch.allclose(a.depth, p.depth, atol=1e-5)


def test_resizing_scales_the_intrinsics(model):
    # a clip at twice the size, with doubled intrinsics, predicts (nearly) what the small clip does
    small = _images(3, 32, 64)
    big = torch.nn.functional.interpolate(small, size=(64, 128), mode="bilinear", align_corners=False)
    K_small = torch.tensor(K_TINY)
    K_big = torch.tensor([2 * K_TINY[0], 2 * K_TINY[1], 2 * (K_TINY[2] + 0.5) - 0.5, 2 * (K_TINY[3] + 0.5) - 0.5])
    seen = []
    forward = model.forward

    def spy(images, intrinsics, **kw):
        seen.append((images.shape, intrinsics.clone()))
        return forward(images, intrinsics, **kw)

    model.forward = spy
    try:
        ps = model.predict(small, K_small, iterations=1)
        pb = model.predict(big, K_big, iterations=1)
    finally:
        del model.forward
    assert seen[1][0] == (1, 3, 3, 32, 64) and torch.allclose(seen[1][1], K_small[None], atol=1e-5)
    assert pb.depth.shape == (1, 64, 128)
    down = torch.nn.functional.avg_pool2d(pb.depth[:, None], 2)[:, 0]
    assert (down - ps.depth).abs().mean() < 0.05 * ps.depth.mean()


def test_without_uncertainty_head_it_is_deepv2d():
    cfg = ModelConfig.preset("cpu").replace(height=32, width=64, uncertainty_head=False)
    model = DeepV2cD(cfg).eval()
    assert model.depth.uncertainty is None and model.num_parameters()["uncertainty"] == 0
    pred = model.predict(_images(2), K_TINY, iterations=1)
    assert pred.sigma is None and pred.confidence is None and pred.entropy.shape == (1, 32, 64)


def test_global_mode_runs(model):
    pred = model.predict(_images(3), K_TINY, iterations=1, mode="global")
    assert pred.depth.shape == (1, 32, 64) and torch.allclose(pred.poses[0, 0], torch.eye(4), atol=1e-6)


def test_predict_keeps_training_mode(model):
    model.train()
    model.predict(_images(2), K_TINY, iterations=1)
    assert model.training
    model.eval()


@pytest.mark.parametrize(
    "images, intrinsics, kwargs, word",
    [
        (torch.rand(3, 32, 64), K_TINY, {}, "expected"),                      # wrong rank
        (torch.rand(1, 1, 3, 32, 64), K_TINY, {}, "at least 2 frames"),      # one frame
        ([np.zeros((32, 64, 3)), np.zeros((32, 60, 3))], K_TINY, {}, "same size"),
        (torch.rand(2, 3, 32, 64), [1.0, 2.0, 3.0], {}, "intrinsics"),        # wrong shape
        (torch.rand(2, 2, 3, 32, 64), torch.rand(3, 4) + 1, {}, "intrinsics"),  # wrong batch
        (torch.rand(2, 3, 32, 64), [0.0, 40.0, 31.5, 15.5], {}, "positive"),  # non-positive focal
        (torch.rand(2, 3, 40, 64), K_TINY, {"resize": False}, "multiples of 32"),
        (torch.rand(2, 4, 32, 64), K_TINY, {}, "colour channels"),
        (torch.rand(2, 3, 32, 64), K_TINY, {"keyframe": 2}, "keyframe"),
        (torch.rand(2, 3, 32, 64), K_TINY, {"iterations": 0}, "iterations"),
        (torch.rand(2, 3, 32, 64), K_TINY, {"mode": "all"}, "mode"),
        (torch.rand(2, 3, 32, 64), K_TINY, {"refine_poses": "yes"}, "refine_poses"),
        ("frames.png", K_TINY, {}, "images"),
    ],
)
def test_bad_input_raises_one_clear_value_error(model, images, intrinsics, kwargs, word):
    with pytest.raises(ValueError, match=word):
        model.predict(images, intrinsics, **kwargs)


@pytest.mark.parametrize("iterations, weighted", [(1, True), (2, True), (2, False)])
def test_photometric_refinement_fits_the_last_poses_through_the_final_depth(model, iterations, weighted):
    """The refined poses are the direct alignment of the motion network's last poses through the
    final depth (its pixels weighed by the last sigma, or alike), appended as the last pose set;
    the depth is the unrefined run's."""
    from deepv2cd.geometry.direct import PhotometricRefinement, refine_poses_photometric, uncertainty_weights

    torch.manual_seed(1)
    images = _images(3, b=1)
    K = torch.tensor([K_TINY])
    settings = PhotometricRefinement()
    model = model.with_settings(sigma_weighted_refinement=weighted)
    with torch.no_grad():
        out = model(images, K, iterations=iterations, intermediate=False, refinement=settings)
        plain = model(images, K, iterations=iterations, intermediate=False)
    m = out.motion[-1]
    assert len(m.poses) == len(plain.motion[-1].poses) + 1
    assert torch.allclose(m.poses[-2], plain.final_poses, atol=1e-5)
    assert torch.allclose(out.final_depth, plain.final_depth, atol=1e-5)
    d = plain.depth[-1]
    weights = uncertainty_weights(d.sigma / d.depth) if weighted else None
    expected, info = refine_poses_photometric(images, plain.final_depth, plain.final_poses, K, settings, weights)
    assert torch.allclose(out.final_poses, expected, atol=1e-5)
    other, _ = refine_poses_photometric(images, plain.final_depth, plain.final_poses, K, settings,
                                        None if weighted else uncertainty_weights(d.sigma / d.depth))
    assert not torch.allclose(other, expected, atol=1e-6)  # the weights make a difference
    assert not torch.allclose(expected, plain.final_poses, atol=1e-4)
    assert (info["cost_after"] <= info["cost_before"]).all()


def test_predict_refines_as_the_config_says(model):
    images = _images(3)
    on = DeepV2cD(model.config.replace(photometric_refinement=True)).eval()
    on.load_state_dict(model.state_dict())
    a = on.predict(images, K_TINY, iterations=2)
    b = model.predict(images, K_TINY, iterations=2, refine_poses=True)
    c = on.predict(images, K_TINY, iterations=2, refine_poses=False)
    d = model.predict(images, K_TINY, iterations=2)
    assert torch.equal(a.poses, b.poses) and torch.equal(a.depth, b.depth)
    assert torch.equal(c.poses, d.poses) and torch.equal(c.depth, d.depth)
    assert not torch.allclose(a.poses, d.poses)


def test_predict_aligns_a_larger_input_at_twice_the_network_size(model):
    """A 2x input: the networks run at their size, the poses are aligned at 2x (one level more)
    through the depth and sigma resized to it; refinement_scale 1 aligns at the network's size."""
    from deepv2cd.geometry import PhotometricRefinement, refine_poses_photometric, uncertainty_weights
    from deepv2cd.models.refinement import refinement_size

    torch.manual_seed(2)
    images = torch.nn.functional.interpolate(_images(3), scale_factor=2.0, mode="bicubic").clamp(0, 255)[None]
    K2 = torch.tensor([[2 * K_TINY[0], 2 * K_TINY[1], 2 * K_TINY[2] + 0.5, 2 * K_TINY[3] + 0.5]])
    on = model.with_settings(photometric_refinement=True)
    plain = on.predict(images, K2, iterations=1, refine_poses=False)
    fine = on.predict(images, K2, iterations=1)
    assert refinement_size((64, 128), (32, 64), 2.0) == (64, 128)
    expected, _ = refine_poses_photometric(images, plain.depth, plain.poses, K2, PhotometricRefinement(levels=4),
                                           uncertainty_weights(plain.sigma / plain.depth))
    assert torch.allclose(fine.poses, expected, rtol=1e-4, atol=5e-4)  # metres vs the internal unit
    assert torch.equal(fine.depth, plain.depth)
    coarse = on.with_settings(refinement_scale=1.0).predict(images, K2, iterations=1)
    assert not torch.allclose(coarse.poses, fine.poses, atol=1e-2)
    assert torch.equal(coarse.depth, plain.depth)
    with pytest.raises(ValueError, match="refinement_scale"):
        model.with_settings(refinement_scale=0.5)


def test_alignment_images_are_aligned_instead_of_the_input(model):
    """The networks see the input; the poses are aligned on the larger frames given, with the
    intrinsics scaled to them, one pyramid level more per doubling, in the caller's frame order."""
    from deepv2cd.geometry import (
        PhotometricRefinement,
        refine_poses_photometric,
        resize_intrinsics,
        uncertainty_weights,
    )

    torch.manual_seed(4)
    small = _images(3)
    # other content than the input's, so that aligning on it cannot be mistaken for aligning the input
    big = torch.nn.functional.interpolate(small.roll(5, dims=-1), scale_factor=2.0, mode="bicubic").clamp(0, 255)
    on = model.with_settings(photometric_refinement=True)
    plain = on.predict(small, K_TINY, iterations=1, refine_poses=False)
    fine = on.predict(small, K_TINY, iterations=1, alignment_images=big)
    K2 = resize_intrinsics(torch.tensor([K_TINY]), (32, 64), (64, 128))
    up = lambda x: torch.nn.functional.interpolate(x[None], size=(64, 128), mode="bilinear")[0]  # noqa: E731
    expected, _ = refine_poses_photometric(big[None], up(plain.depth), plain.poses, K2, PhotometricRefinement(levels=4),
                                           uncertainty_weights(up(plain.sigma) / up(plain.depth)))
    assert torch.allclose(fine.poses, expected, rtol=1e-4, atol=5e-4)
    assert torch.equal(fine.depth, plain.depth)
    assert not torch.allclose(fine.poses, on.predict(small, K_TINY, iterations=1).poses, atol=1e-3)
    # another keyframe: the frames given follow the caller's order like the images
    k1 = on.predict(small, K_TINY, iterations=1, keyframe=1, alignment_images=big)
    k1_same = on.predict(small[[1, 0, 2]], K_TINY, iterations=1, alignment_images=big[[1, 0, 2]])
    assert torch.allclose(k1.poses[0, [1, 0, 2]], k1_same.poses[0], atol=1e-5)
    with pytest.raises(ValueError, match="alignment_images: expected the clip's 1 x 3 frames"):
        on.predict(small, K_TINY, iterations=1, alignment_images=big[:2])


def test_depth_after_refinement_gives_the_depth_of_the_poses_returned(model):
    """With depth_after_refinement the depth and sigma are the depth network's through the refined
    poses, i.e. what known poses give; without it they are those of the motion network's poses."""
    torch.manual_seed(3)
    images = _images(3)
    on = model.with_settings(photometric_refinement=True)
    before = on.predict(images, K_TINY, iterations=1)
    after = on.with_settings(depth_after_refinement=True).predict(images, K_TINY, iterations=1)
    assert torch.equal(after.poses, before.poses)
    known = on.predict(images, K_TINY, iterations=1, poses=after.poses, refine_poses=False)
    assert torch.allclose(after.depth, known.depth, rtol=1e-5) and torch.allclose(after.sigma, known.sigma, rtol=1e-5)
    assert not torch.allclose(after.depth, before.depth, rtol=1e-3)
    # without the refinement there is nothing to run again
    plain = on.with_settings(depth_after_refinement=True).predict(images, K_TINY, iterations=1, refine_poses=False)
    assert torch.equal(plain.depth, on.predict(images, K_TINY, iterations=1, refine_poses=False).depth)


def test_with_settings_changes_only_inference_settings(model):
    other = model.with_settings(photometric_refinement=True, sigma_calibration=0.5)
    assert other.config == model.config.replace(photometric_refinement=True, sigma_calibration=0.5)
    assert all(torch.equal(v, other.state_dict()[k]) for k, v in model.state_dict().items())
    images = _images(2)
    a, b = model.predict(images, K_TINY, iterations=1), other.predict(images, K_TINY, iterations=1, refine_poses=False)
    assert torch.allclose(b.sigma, 0.5 * a.sigma) and torch.equal(a.depth, b.depth)
    with pytest.raises(ValueError, match="width shape the networks"):
        model.with_settings(width=128)
    with torch.inference_mode():  # a copy made under inference mode still predicts
        c = model.with_settings(sigma_calibration=0.5).predict(images, K_TINY, iterations=1, refine_poses=False)
    assert torch.equal(c.sigma, b.sigma)


def test_forward_rejects_sizes_it_cannot_divide(model):
    with pytest.raises(ValueError, match="multiples of 32"):
        model(torch.rand(1, 2, 3, 48, 64), torch.tensor([K_TINY]))
