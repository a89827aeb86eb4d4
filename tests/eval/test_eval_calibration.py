"""Sigma's calibration against the Laplace distribution it is the scale of (closed forms)."""

import math

import numpy as np
import pytest
import torch

from deepv2cd.eval.calibration import (
    COVERAGE_K,
    LEVELS,
    CalibrationAccumulator,
    calibration_table,
    laplace_coverage,
    laplace_radius,
    plot_reliability,
)


def _laplace_image(scale_true: float, scale_pred: float, n: int = 400000, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    u = torch.rand(n, generator=gen, dtype=torch.float64) - 0.5
    e = -scale_true * torch.sign(u) * torch.log1p(-2 * u.abs())  # inverse CDF of Laplace(0, b)
    gt = torch.full((n,), 20.0, dtype=torch.float64)
    return gt + e, gt, torch.full_like(gt, scale_pred)


def test_closed_forms():
    assert laplace_coverage(1.0) == pytest.approx(1 - math.exp(-1))
    for p in LEVELS:
        assert laplace_coverage(laplace_radius(p)) == pytest.approx(p)


def test_a_calibrated_sigma_covers_as_the_laplace_distribution_says():
    acc = CalibrationAccumulator()
    acc.add(*_laplace_image(2.0, 2.0))
    r = acc.results()
    for k in COVERAGE_K:
        assert r["coverage"][f"{k:g}"]["observed"] == pytest.approx(1 - math.exp(-k), abs=0.003)
    assert r["calibration_error"] < 0.003
    assert r["sigma_scale"] == pytest.approx(1.0, abs=0.02)


def test_an_over_and_an_under_confident_sigma_are_told_apart():
    over, under = CalibrationAccumulator(), CalibrationAccumulator()
    over.add(*_laplace_image(2.0, 1.0))    # sigma half the true scale: too few pixels inside
    under.add(*_laplace_image(2.0, 4.0))   # twice the true scale: too many
    ro, ru = over.results(), under.results()
    # within k sigma_pred = k/2 true scales: 1 - exp(-k / 2); within k sigma_pred = 2k: 1 - exp(-2k)
    assert ro["coverage"]["1"]["observed"] == pytest.approx(1 - math.exp(-0.5), abs=0.003)
    assert ru["coverage"]["1"]["observed"] == pytest.approx(1 - math.exp(-2.0), abs=0.003)
    assert ro["sigma_scale"] == pytest.approx(2.0, rel=0.02) and ru["sigma_scale"] == pytest.approx(0.5, rel=0.02)
    expected_error = np.mean([abs((1 - (1 - p) ** 0.5) - p) for p in LEVELS])  # obs = 1 - (1-p)^(1/2)
    assert ro["calibration_error"] == pytest.approx(expected_error, abs=0.003)


def test_pixels_are_pooled_and_the_mask_is_applied():
    acc = CalibrationAccumulator()
    aligned, gt, sigma = _laplace_image(1.0, 1.0, n=1000)
    mask = torch.zeros_like(gt, dtype=torch.bool)
    mask[:300] = True
    acc.add(aligned, gt, sigma, mask=mask)
    acc.add(gt + 10.0, gt, sigma)  # every pixel 10 sigma off
    r = acc.results()
    assert r["pixels"] == 1300
    assert r["coverage"]["3"]["observed"] <= 300 / 1300 + 1e-9
    assert CalibrationAccumulator().results() == {}


def test_table_and_plot(tmp_path):
    acc = CalibrationAccumulator()
    acc.add(*_laplace_image(2.0, 1.0, n=5000))
    results = {"calibration": acc.results()}
    headers, rows = calibration_table(results)
    assert headers[1] == "|e| <= 0.5 sigma" and rows[1][2] == "63.2 %"
    assert plot_reliability(tmp_path / "r.png", results) and (tmp_path / "r.png").stat().st_size > 1000
    assert calibration_table({}) is None and not plot_reliability(tmp_path / "n.png", {})
