"""Depth metrics against a hand-computed example and an independent numpy transcription of the
published evaluation loops (Monodepth2's scale-then-clamp, DeepV2D's clamp-then-scale)."""

import numpy as np
import pytest
import torch

from deepv2cd.eval import crop_bounds, crop_mask, depth_metrics, median, protocol_for, region_metrics


def _reference(pred, gt, scaling, min_depth, max_depth, crop_rows_cols=None, clamp_first=False):
    """Per image: mask, crop, align, clamp, the seven formulas, mean over images (plain numpy)."""
    rows = []
    for p, g in zip(pred.astype(np.float64), gt.astype(np.float64)):
        mask = (g > min_depth) & (g < max_depth)
        if crop_rows_cols is not None:
            t, b, l, r = crop_rows_cols
            box = np.zeros_like(mask)
            box[t:b, l:r] = True
            mask &= box
        if not mask.any():
            continue
        pv, gv = p[mask].copy(), g[mask]
        if clamp_first:
            pv = np.clip(pv, min_depth, max_depth)
        if scaling in ("median", "median_of_ratios"):
            pv = pv * np.median(gv / pv)
        elif scaling == "ratio_of_medians":
            pv = pv * (np.median(gv) / np.median(pv))
        if not clamp_first:
            pv = np.clip(pv, min_depth, max_depth)
        th = np.maximum(gv / pv, pv / gv)
        rows.append([
            np.mean(np.abs(gv - pv) / gv), np.mean((gv - pv) ** 2 / gv), np.sqrt(np.mean((gv - pv) ** 2)),
            np.sqrt(np.mean((np.log(gv) - np.log(pv)) ** 2)), np.mean(th < 1.25), np.mean(th < 1.25**2),
            np.mean(th < 1.25**3),
        ])
    return dict(zip(("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"), np.mean(rows, axis=0)))


def test_hand_computed_example():
    # Four pixels with ground truth (one without), metric evaluation.
    gt = torch.tensor([[2.0, 4.0], [10.0, 0.0]])
    pred = torch.tensor([[2.5, 4.0], [5.0, 3.0]])
    m = depth_metrics(pred, gt, scaling="none")
    # errors: 0.5, 0, 5 -> abs rel (0.25 + 0 + 0.5) / 3; sq rel (0.125 + 0 + 2.5) / 3
    assert m["abs_rel"] == pytest.approx(0.75 / 3)
    assert m["sq_rel"] == pytest.approx(2.625 / 3)
    assert m["rmse"] == pytest.approx(np.sqrt(25.25 / 3))
    assert m["rmse_log"] == pytest.approx(np.sqrt((np.log(2 / 2.5) ** 2 + np.log(2.0) ** 2) / 3))
    # ratios 1.25 (not < 1.25), 1, 2 -> a1 = 1/3, a2 = 2/3 (2 > 1.5625), a3 = 2/3 (2 > 1.953)
    assert (m["a1"], m["a2"], m["a3"]) == pytest.approx((1 / 3, 2 / 3, 2 / 3))

    # Median of gt / pred = median(0.8, 1, 2) = 1 -> unchanged; ratio of medians = 4 / 4 = 1.
    assert depth_metrics(pred, gt, scaling="median")["abs_rel"] == pytest.approx(0.75 / 3)
    # A doubled prediction is undone exactly by median scaling.
    m2, scales = depth_metrics(pred * 2, gt, scaling="median", return_scales=True)
    assert float(scales[0]) == pytest.approx(0.5)
    assert m2["abs_rel"] == pytest.approx(0.75 / 3)


def test_median_is_numpys_for_even_sizes():
    x = torch.tensor([5.0, 1.0, 3.0, 10.0])
    assert float(median(x)) == np.median(x.numpy()) == 4.0
    assert float(median(torch.tensor([3.0, 1.0, 2.0]))) == 2.0


@pytest.mark.parametrize("scaling", ["median", "median_of_ratios", "ratio_of_medians", "none"])
@pytest.mark.parametrize("clamp_first", [False, True])
def test_matches_numpy_reference_on_random_data(scaling, clamp_first):
    rng = np.random.default_rng(3)
    gt = rng.uniform(0.5, 100.0, size=(3, 37, 53))
    gt[rng.random(gt.shape) < 0.6] = 0.0  # sparse like lidar, and some beyond 80 m
    pred = gt * rng.uniform(0.3, 3.0) * np.exp(rng.normal(0, 0.3, gt.shape)) + rng.uniform(0, 2, gt.shape)
    pred[rng.random(gt.shape) < 0.02] = 150.0  # predictions beyond the cap get clamped
    ref = _reference(pred, gt, scaling, 1e-3, 80.0, clamp_first=clamp_first)
    got = depth_metrics(pred, gt, scaling=scaling, clamp_before_scaling=clamp_first)
    for k, v in ref.items():
        assert got[k] == pytest.approx(v, rel=1e-10, abs=1e-12), k
    # Tensors and float32 inputs give the same numbers (computed in float64).
    got32 = depth_metrics(torch.from_numpy(pred).float(), torch.from_numpy(gt).float(), scaling=scaling,
                          clamp_before_scaling=clamp_first)
    assert got32["abs_rel"] == pytest.approx(ref["abs_rel"], rel=1e-5)


def test_scaling_modes_differ_and_order_matters():
    rng = np.random.default_rng(0)
    gt = rng.uniform(1, 70, size=(1, 20, 20))
    pred = gt * np.exp(rng.normal(0, 0.5, gt.shape))
    mor = depth_metrics(pred, gt, scaling="median")["abs_rel"]
    rom = depth_metrics(pred, gt, scaling="ratio_of_medians")["abs_rel"]
    assert mor != pytest.approx(rom, rel=1e-6)
    far = pred * 3  # beyond 80 m before scaling: the clamp order changes the result
    assert depth_metrics(far, gt)["abs_rel"] != pytest.approx(
        depth_metrics(far, gt, clamp_before_scaling=True)["abs_rel"], rel=1e-6)


def test_crop_bounds_for_kitti_size():
    # np.int32 truncation of the published fractions on a 375 x 1242 image.
    assert crop_bounds(375, 1242, "garg") == (153, 371, 44, 1197)
    assert crop_bounds(375, 1242, "eigen") == (124, 342, 44, 1197)
    assert crop_bounds(375, 1242, None) == (0, 375, 0, 1242)
    # Another native KITTI size.
    assert crop_bounds(370, 1224, "garg") == (151, 366, 43, 1180)
    m = crop_mask(375, 1242, "garg")
    assert m[153, 44] and m[370, 1196] and not m[152, 44] and not m[371, 100] and not m[200, 43]
    assert not m[200, 1197]
    assert int(m.sum()) == (371 - 153) * (1197 - 44)
    # Manydepth's Cityscapes region on the full and on the top-75 % ground truth.
    assert crop_bounds(1024, 2048, "cityscapes") == (256, 768, 192, 1856)
    assert crop_bounds(768, 2048, "cityscapes") == (256, 768, 192, 1856)
    assert crop_bounds(64, 128, "cityscapes") == (16, 48, 12, 116)
    with pytest.raises(ValueError, match="crop"):
        crop_bounds(10, 10, "garg2")


@pytest.mark.parametrize("crop", ["garg", "eigen"])
def test_crop_matches_reference_at_native_kitti_size(crop):
    rng = np.random.default_rng(1)
    gt = rng.uniform(0.5, 90, size=(1, 375, 1242))
    gt[rng.random(gt.shape) < 0.9] = 0
    pred = gt * 1.7 + rng.normal(0, 1.0, gt.shape) ** 2
    pred[pred <= 0] = 1.0
    bounds = crop_bounds(375, 1242, crop)
    ref = _reference(pred, gt, "median", 1e-3, 80.0, bounds)
    got = depth_metrics(pred, gt, crop=crop)
    assert got["abs_rel"] == pytest.approx(ref["abs_rel"], rel=1e-10)
    assert got["rmse"] == pytest.approx(ref["rmse"], rel=1e-10)
    assert got["abs_rel"] != pytest.approx(depth_metrics(pred, gt)["abs_rel"], rel=1e-6)


def test_regions_split_dynamic_static_all():
    # A KITTI-2015-like map: a moving car (dynamic) with a 20 % error, static scene with 5 %.
    gt = torch.full((1, 30, 40), 20.0)
    gt[0, ::3] = 0.0  # no ground truth on every third row
    dyn = torch.zeros(1, 30, 40, dtype=torch.bool)
    dyn[0, 10:20, 5:15] = True
    pred = gt * 1.05
    pred[dyn] = gt[dyn] * 1.2
    r = region_metrics(pred, gt, dyn, scaling="none")
    assert r["dynamic"]["abs_rel"] == pytest.approx(0.2)
    assert r["static"]["abs_rel"] == pytest.approx(0.05)
    n_dyn = int((dyn & (gt > 0)).sum())
    n_all = int((gt > 0).sum())
    assert r["dynamic"]["pixels"] == n_dyn and r["all"]["pixels"] == n_all
    assert r["static"]["pixels"] == n_all - n_dyn
    assert r["all"]["abs_rel"] == pytest.approx((0.2 * n_dyn + 0.05 * (n_all - n_dyn)) / n_all)
    assert r["dynamic"]["a1"] == pytest.approx(1.0) and r["all"]["a1"] == pytest.approx(1.0)
    # "all" equals depth_metrics on the same pixels, and one scale is shared by all regions.
    assert r["all"]["abs_rel"] == pytest.approx(depth_metrics(pred, gt, scaling="none")["abs_rel"])
    # Median scaling: most pixels are static, so median(gt / pred) = 1 / (3 * 1.05) aligns the static
    # scene exactly and leaves the car 1.2 / 1.05 too far.
    rs = region_metrics(pred * 3, gt, dyn, scaling="median")
    assert rs["static"]["abs_rel"] == pytest.approx(0.0, abs=1e-12)
    assert rs["dynamic"]["abs_rel"] == pytest.approx(1.2 / 1.05 - 1, rel=1e-9)
    # An image without moving pixels is left out of the dynamic average only.
    r2 = region_metrics(torch.cat([pred, gt * 1.1]), torch.cat([gt, gt]), torch.cat([dyn, torch.zeros_like(dyn)]),
                        scaling="none")
    assert r2["dynamic"]["images"] == 1 and r2["static"]["images"] == 2
    assert r2["dynamic"]["abs_rel"] == pytest.approx(0.2)


def test_bad_input_is_one_clear_error():
    gt = torch.ones(2, 4, 4)
    with pytest.raises(ValueError, match="pred"):
        depth_metrics(torch.ones(2, 4, 5), gt)
    with pytest.raises(ValueError, match="scaling"):
        depth_metrics(gt, gt, scaling="mean")
    with pytest.raises(ValueError, match="not finite"):
        depth_metrics(torch.full((2, 4, 4), float("nan")), gt)
    with pytest.raises(ValueError, match="shape"):
        depth_metrics(torch.ones(4), torch.ones(4))
    assert np.isnan(depth_metrics(gt, torch.zeros(2, 4, 4))["abs_rel"])  # no ground truth anywhere


def test_protocols_name_their_settings():
    p = protocol_for("kitti-eigen")
    assert p.crop == "garg" and p.max_depth == 80 and p.scaling == "median"
    assert protocol_for("cityscapes").crop == "cityscapes"
    assert protocol_for("kitti2015").regions
    d = protocol_for("kitti-eigen", crop="none", scaling="ratio_of_medians").to_dict()
    assert d["crop"] is None and "Monodepth2" in d["scaling_definition"]
    with pytest.raises(ValueError, match="unknown data set"):
        protocol_for("nyu")
