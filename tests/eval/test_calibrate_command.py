"""``deepv2cd calibrate``: the fitted factor makes the median of |e| / sigma right on the clips it saw."""

import dataclasses
import json
import math

import pytest
import torch

from deepv2cd.cli import main
from deepv2cd.models import DeepV2cD, ModelConfig


def _tiny(path, **changes):
    torch.manual_seed(0)
    cfg = dataclasses.replace(ModelConfig.preset("cpu"), height=64, width=128, frames=3, iterations=1, **changes)
    DeepV2cD(cfg).save(path, record={"steps": 0})
    return path


def test_calibrated_sigma_has_its_median_right_and_keeps_its_ranking(tmp_path, capsys):
    ckpt = _tiny(tmp_path / "tiny")
    out = tmp_path / "calibrated"
    assert main(["calibrate", "--checkpoint", str(ckpt), "--data", "synthdrive", "--limit", "2", "--out", str(out),
                 "--no-progress"]) == 0
    printed = json.loads(capsys.readouterr().out)
    model = DeepV2cD.from_pretrained(out)
    factor = model.config.sigma_calibration
    assert factor == pytest.approx(printed["sigma_calibration"]) and factor != 1.0
    fit = model.training_record["sigma_calibration"]
    assert fit["split"] == "val" and fit["clips"] == 2 and model.training_record["steps"] == 0
    # the same weights, and predict's sigma is scaled by exactly the factor
    plain = DeepV2cD.from_pretrained(ckpt)
    images, K = torch.rand(1, 3, 3, 64, 128) * 255, torch.tensor([[80.0, 80.0, 63.5, 31.5]])
    a, b = plain.predict(images, K), model.predict(images, K)
    assert torch.equal(a.depth, b.depth) and torch.allclose(b.sigma, factor * a.sigma, rtol=1e-6)
    # on the clips it was fitted on, eval now finds the median right (sigma_scale 1) and the same AUSE
    from deepv2cd.data import SynthDrive
    from deepv2cd.eval import evaluate

    val = SynthDrive.split("val", frames=3, size=(64, 128))
    evals = {name: evaluate(DeepV2cD.from_pretrained(path), val, "synthdrive", None, limit=2, report=False,
                            progress=False) for name, path in (("plain", ckpt), ("calibrated", out))}
    assert evals["plain"]["calibration"]["sigma_scale"] == pytest.approx(factor, rel=1e-6)
    assert evals["calibrated"]["calibration"]["sigma_scale"] == pytest.approx(1.0, abs=1e-4)
    ause = [evals[k]["sparsification"]["sigma"]["abs_rel"]["ause"] for k in ("plain", "calibrated")]
    assert ause[0] == pytest.approx(ause[1], abs=1e-9)
    assert math.isfinite(evals["calibrated"]["calibration"]["calibration_error"])


def test_calibrate_refuses_what_it_cannot_do(tmp_path, capsys):
    deepv2d = _tiny(tmp_path / "deepv2d", uncertainty_head=False)
    assert main(["calibrate", "--checkpoint", str(deepv2d), "--data", "synthdrive", "--limit", "1", "--out",
                 str(tmp_path / "x"), "--no-progress"]) == 2
    assert "no uncertainty head" in capsys.readouterr().err
    ckpt = _tiny(tmp_path / "tiny")
    assert main(["calibrate", "--checkpoint", str(ckpt), "--data", "synthdrive", "--limit", "1", "--out",
                 str(ckpt), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists" in err[0]
