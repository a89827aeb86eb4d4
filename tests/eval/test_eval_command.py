"""``deepv2cd eval`` end to end on a saved, untrained cpu-preset model, and its bad-input errors."""

import dataclasses
import importlib
import json

import pytest

from deepv2cd.cli import main


def _needs(module: str, name: str):
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        pytest.skip(f"{module}.{name} is not available")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """An untrained cpu-preset model, shrunk so that 8 clips evaluate in seconds."""
    DeepV2cD = _needs("deepv2cd.models", "DeepV2cD")
    ModelConfig = _needs("deepv2cd.models", "ModelConfig")
    import torch

    torch.manual_seed(0)
    cfg = dataclasses.replace(ModelConfig.preset("cpu"), height=64, width=128, frames=3, iterations=1)
    path = tmp_path_factory.mktemp("ckpt") / "tiny"
    DeepV2cD(cfg).save(path)
    return path


def test_eval_with_pose_refinement_records_it_and_changes_the_poses(checkpoint, tmp_path):
    _needs("deepv2cd.data.synthdrive", "SynthDrive")
    runs = {}
    for flag in ("--refine-poses", "--no-refine-poses"):
        out = tmp_path / flag
        assert main(["eval", "--checkpoint", str(checkpoint), "--data", "synthdrive", "--limit", "2", "--out",
                     str(out), "--no-report", "--no-progress", flag]) == 0
        runs[flag] = json.loads((out / "metrics.json").read_text())
    on, off = runs["--refine-poses"], runs["--no-refine-poses"]
    assert on["protocol"]["pose_refinement"].startswith("photometric") and off["protocol"]["pose_refinement"] == "none"
    assert on["depth"]["abs_rel"] == off["depth"]["abs_rel"]  # the depth is not touched
    assert on["poses"]["rot_deg"] != off["poses"]["rot_deg"]
    assert on["protocol"]["refinement_scale"] == 2.0 and off["protocol"]["refinement_scale"] is None
    out = tmp_path / "x3"
    assert main(["eval", "--checkpoint", str(checkpoint), "--data", "synthdrive", "--limit", "1", "--out",
                 str(out), "--no-report", "--no-progress", "--refine-poses", "--refinement-scale", "3"]) == 0
    assert json.loads((out / "metrics.json").read_text())["protocol"]["refinement_scale"] == 3.0


def _one_line_error(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("deepv2cd eval: error: "), err
    return err[0]


def test_eval_synthdrive_writes_metrics_and_report(checkpoint, tmp_path, capsys):
    _needs("deepv2cd.data.synthdrive", "SynthDrive")
    from test_eval_runner import check_schema

    out = tmp_path / "eval"
    assert main(["eval", "--checkpoint", str(checkpoint), "--data", "synthdrive", "--limit", "8", "--out", str(out),
                 "--samples", "2", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "protocol: synthdrive" in printed and "Abs Rel" in printed
    results = json.loads((out / "metrics.json").read_text())
    check_schema(results)
    assert results["count"] + results["skipped"] == 8
    assert results["protocol"]["iterations"] == 1 and results["protocol"]["size"] == [64, 128]
    assert results["protocol"]["pose_refinement"] == "none"  # the config's default
    assert results["model"]["config"]["width"] == 128 and results["model"]["checkpoint"].endswith("tiny")
    assert 0 < results["depth"]["abs_rel"] < 10 and 0 <= results["depth"]["a1"] <= 1
    md = (out / "report.md").read_text()
    assert "![sparsification](figures/sparsification.png)" in md
    for kind in ("image", "depth", "gt", "error", "sigma", "entropy"):
        assert (out / "figures" / f"sample01_{kind}.png").stat().st_size > 500
        assert f"figures/sample00_{kind}.png" in md
    assert (out / "report.html").read_text().count("data:image/png;base64,") >= 13


def test_missing_checkpoint(tmp_path, capsys):
    out = tmp_path / "eval"
    line = _one_line_error(capsys, ["eval", "--checkpoint", str(tmp_path / "nothing"), "--data", "synthdrive",
                                    "--out", str(out)])
    assert "nothing.safetensors" in line
    assert not out.exists()


def test_root_that_is_not_the_data_set(checkpoint, tmp_path, capsys):
    _needs("deepv2cd.data.kitti", "KITTIRaw")
    root = tmp_path / "not_kitti"
    root.mkdir()
    (root / "readme.txt").write_text("holiday photos")
    out = tmp_path / "eval"
    line = _one_line_error(capsys, ["eval", "--checkpoint", str(checkpoint), "--data", "kitti-eigen",
                                    "--root", str(root), "--out", str(out), "--no-progress"])
    assert str(root) in line or "not_kitti" in line or "split" in line
    assert not out.exists()


def test_empty_split(checkpoint, tmp_path, capsys, monkeypatch):
    import torch

    from deepv2cd.data import registry

    monkeypatch.setitem(registry.DATASETS, "synthdrive", lambda req: torch.utils.data.TensorDataset(torch.zeros(0)))
    out = tmp_path / "eval"
    line = _one_line_error(capsys, ["eval", "--checkpoint", str(checkpoint), "--data", "synthdrive",
                                    "--out", str(out), "--no-progress"])
    assert "empty" in line
    assert not out.exists() and not list(tmp_path.iterdir())


def test_existing_output_is_refused(tmp_path, capsys, checkpoint):
    out = tmp_path / "eval"
    out.mkdir()
    (out / "metrics.json").write_text("{}")
    line = _one_line_error(capsys, ["eval", "--checkpoint", str(checkpoint), "--data", "synthdrive",
                                    "--out", str(out)])
    assert "not empty" in line
    assert (out / "metrics.json").read_text() == "{}"


def test_eval_with_known_poses(checkpoint, tmp_path, capsys):
    _needs("deepv2cd.data.synthdrive", "SynthDrive")
    out = tmp_path / "known"
    assert main(["eval", "--checkpoint", str(checkpoint), "--data", "synthdrive", "--limit", "2", "--out", str(out),
                 "--no-report", "--no-progress", "--known-poses"]) == 0
    known = json.loads((out / "metrics.json").read_text())
    assert known["protocol"]["poses_given"] == "ground truth" and known["poses"] == {}
    assert "poses given: ground truth" in capsys.readouterr().out
    err = _one_line_error(capsys, ["eval", "--checkpoint", str(checkpoint), "--data", "synthdrive", "--out",
                                   str(tmp_path / "x"), "--known-poses", "--refine-poses"])
    assert "--refine-poses and --pose-source do not apply" in err
    err = _one_line_error(capsys, ["eval", "--checkpoint", str(checkpoint), "--data", "synthdrive", "--out",
                                   str(tmp_path / "x"), "--known-poses", "--pose-source", "five-point"])
    assert "--pose-source do not apply" in err


def test_eval_frames_sets_the_clip_length(checkpoint, tmp_path, capsys):
    _needs("deepv2cd.data.synthdrive", "SynthDrive")
    out = tmp_path / "two"
    assert main(["eval", "--checkpoint", str(checkpoint), "--data", "synthdrive", "--limit", "1", "--out", str(out),
                 "--no-report", "--no-progress", "--frames", "2"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["protocol"]["frames"] == 2 and len(metrics["poses"]["per_frame"]["rot_deg"]) == 1
    capsys.readouterr()
    for argv, message in ((["--frames", "1"], "--frames: a clip needs"),
                          (["--data-option", "frames=3"], "use --frames")):
        err = _one_line_error(capsys, ["eval", "--checkpoint", str(checkpoint), "--data", "synthdrive", "--out",
                                       str(tmp_path / "x"), *argv])
        assert message in err


def test_eval_data_options_reach_the_data_set_and_the_record(checkpoint, tmp_path):
    """SynthRoom pairs three frames apart turn about three times as far as consecutive ones, and
    metrics.json says which were evaluated."""
    identity = {}
    for spacing in (1, 3):
        out = tmp_path / f"spacing{spacing}"
        assert main(["eval", "--checkpoint", str(checkpoint), "--data", "synthroom", "--limit", "2", "--out", str(out),
                     "--no-report", "--no-progress", "--frames", "2",
                     "--data-option", f"spacing=[{spacing}, {spacing}]"]) == 0
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["protocol"]["data_options"] == {"spacing": [spacing, spacing]}
        identity[spacing] = metrics["poses"]["identity_rot_deg"]
    assert 2.0 < identity[3] / identity[1] < 4.0
