"""Sparsification: oracle AUSE 0, a perfect uncertainty matches the oracle, random gives AURG ~ 0,
and the whole procedure matches a direct step-by-step numpy version of mono-uncertainty's."""

import numpy as np
import pytest
import torch

from deepv2cd.eval import curve_area, sparsification


def _step_by_step(gt, pred, unc, steps=50):
    """Mask per removal level from percentile thresholds, metric on the mask, trapezoid areas."""
    removed = [100.0 / steps * t for t in range(steps)]
    x = np.linspace(0.0, 1.0, steps + 1)
    ratio = np.maximum(gt / pred, pred / gt)
    per_pixel = {"abs_rel": np.abs(gt - pred) / gt, "rmse": (gt - pred) ** 2, "a1": ratio}

    def metric(m, sel):
        if m == "abs_rel":
            return np.mean(np.abs(gt[sel] - pred[sel]) / gt[sel])
        if m == "rmse":
            return np.sqrt(np.mean((gt[sel] - pred[sel]) ** 2))
        return np.mean(ratio[sel] >= 1.25)

    def curve(m, score):  # score: higher = more certain
        return np.array([metric(m, score >= np.percentile(score, q)) for q in removed])

    def area(y):
        y = np.append(y, 0.0)
        return float(np.sum((y[1:] + y[:-1]) / 2 * np.diff(x)))

    out = {}
    for m in ("abs_rel", "rmse", "a1"):
        c, o = curve(m, -unc), curve(m, -per_pixel[m])
        full = metric(m, np.ones_like(gt, dtype=bool))
        out[m] = {"curve": c, "oracle": o, "ause": area(c) - area(o), "aurg": full - area(c)}
    return out


def _scene(seed=0, shape=(2, 24, 32)):
    g = torch.Generator().manual_seed(seed)
    gt = torch.rand(shape, generator=g) * 60 + 2
    pred = gt * torch.exp(0.25 * torch.randn(shape, generator=g))
    gt[torch.rand(shape, generator=g) < 0.3] = 0.0
    return gt, pred


def test_matches_step_by_step_reference():
    gt, pred = _scene(1)
    unc = (pred - gt).abs() / gt.clamp_min(1) + 0.2 * torch.rand(gt.shape)
    got = sparsification(pred, gt, unc)
    refs = []
    for b in range(gt.shape[0]):
        v = gt[b] > 0
        refs.append(_step_by_step(gt[b][v].double().numpy(), pred[b][v].double().numpy(), unc[b][v].double().numpy()))
    for m in ("abs_rel", "rmse", "a1"):
        for key in ("curve", "oracle"):
            ref = np.mean([r[m][key] for r in refs], axis=0)
            np.testing.assert_allclose(got[m][key], ref, rtol=1e-9, atol=1e-12, err_msg=f"{m} {key}")
        for key in ("ause", "aurg"):
            assert got[m][key] == pytest.approx(np.mean([r[m][key] for r in refs]), rel=1e-9, abs=1e-12)
    assert got["images"] == 2 and len(got["abs_rel"]["curve"]) == 50 and got["removed"][1] == 0.02


def test_oracle_and_perfect_uncertainty():
    gt, pred = _scene(2)
    valid = gt > 0
    abs_err = torch.where(valid, (pred - gt).abs() / gt.clamp_min(1e-9), torch.zeros_like(gt))
    s = sparsification(pred, gt, abs_err)
    # Ranking by the true abs rel error is the oracle for abs rel: AUSE 0, identical curves.
    assert s["abs_rel"]["ause"] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(s["abs_rel"]["curve"], s["abs_rel"]["oracle"], atol=1e-12)
    # The oracle's curve (a perfect uncertainty's) never increases as pixels are removed.
    curve = np.array(s["abs_rel"]["curve"])
    assert np.all(np.diff(curve) <= 1e-12)
    for m in ("rmse", "a1"):
        assert np.all(np.diff(s[m]["oracle"]) <= 1e-12)
    # Squared error is the oracle ranking of RMSE, the ratio that of the outlier rate.
    sq = torch.where(valid, (pred - gt) ** 2, torch.zeros_like(gt))
    assert sparsification(pred, gt, sq)["rmse"]["ause"] == pytest.approx(0.0, abs=1e-12)
    ratio = torch.where(valid, torch.maximum(gt / pred, pred / gt.clamp_min(1e-9)), torch.zeros_like(gt))
    assert sparsification(pred, gt, ratio)["a1"]["ause"] == pytest.approx(0.0, abs=1e-12)
    # Any other ranking is worse than the oracle: AUSE > 0; a perfect one has a large AURG.
    noisy = abs_err + 0.5 * torch.rand(gt.shape) * abs_err.mean()
    assert sparsification(pred, gt, noisy)["abs_rel"]["ause"] > 0
    assert s["abs_rel"]["aurg"] > 0.3 * s["abs_rel"]["full"]


def test_random_uncertainty_has_aurg_near_zero():
    gt, pred = _scene(3, shape=(6, 48, 64))
    s = sparsification(pred, gt, torch.rand(gt.shape))
    for m in ("abs_rel", "rmse", "a1"):
        assert abs(s[m]["aurg"]) < 0.05 * s[m]["full"], m
        np.testing.assert_allclose(s[m]["random"], s[m]["full"])
        assert s[m]["ause"] > 0.1 * s[m]["full"]  # far from the oracle


def test_inverted_uncertainty_is_worse_than_random():
    gt, pred = _scene(4)
    err = torch.where(gt > 0, (pred - gt).abs() / gt.clamp_min(1e-9), torch.zeros_like(gt))
    s = sparsification(pred, gt, -err)
    assert s["abs_rel"]["aurg"] < 0
    assert np.all(np.diff(s["abs_rel"]["curve"]) >= -1e-12)


def test_keep_metrics_and_mask():
    gt = torch.full((1, 10, 10), 10.0)
    pred = gt.clone()
    pred[0, :2] = 20.0  # 20 % of the pixels are wrong by 100 % ...
    unc = torch.zeros_like(gt)
    unc[0, :2] = 1.0 + 0.01 * torch.arange(20.0).reshape(2, 10)  # ... and flagged as uncertain
    s = sparsification(pred, gt, unc)
    assert s["keep"]["100"]["abs_rel"] == pytest.approx(0.2)
    assert s["keep"]["80"]["abs_rel"] == pytest.approx(0.0)
    assert s["keep"]["80"]["a1"] == pytest.approx(1.0)   # seven metrics: a1 is delta < 1.25 here
    assert s["keep"]["90"]["abs_rel"] == pytest.approx(10 / 90)  # the 10 most uncertain are gone
    assert s["a1"]["full"] == pytest.approx(0.2)         # in the curves a1 is the outlier rate
    # Ties stay together: a constant uncertainty removes nothing at any step.
    flat = sparsification(pred, gt, torch.ones_like(gt))
    np.testing.assert_allclose(flat["abs_rel"]["curve"], 0.2)
    # The mask restricts the evaluated pixels.
    m = torch.zeros_like(gt, dtype=torch.bool)
    m[0, 5:] = True
    assert sparsification(pred, gt, unc, mask=m)["abs_rel"]["full"] == pytest.approx(0.0)


def test_curve_area_and_bad_input():
    assert curve_area([1.0] * 50) == pytest.approx(1.0 - 0.01)  # the value 0 appended at 100 % removed
    gt = torch.ones(1, 4, 4)
    with pytest.raises(ValueError, match="uncertainty"):
        sparsification(gt, gt, torch.ones(1, 4, 5))
    with pytest.raises(ValueError, match="positive"):
        sparsification(torch.zeros(1, 4, 4), gt, gt)
    with pytest.raises(ValueError, match="steps"):
        sparsification(gt, gt, gt, steps=0)
    empty = sparsification(gt, torch.zeros(1, 4, 4), gt)
    assert empty["images"] == 0 and np.isnan(empty["abs_rel"]["ause"])
