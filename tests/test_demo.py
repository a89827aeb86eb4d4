"""``deepv2cd demo``: a SynthDrive clip, the predict outputs and the ground-truth comparison."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

import deepv2cd.commands.demo as demo_cmd
from deepv2cd.cli import main
from deepv2cd.data import Clip
from deepv2cd.geometry import se3_exp


def _synthdrive_available() -> bool:
    try:
        from deepv2cd.data.synthdrive import SynthDrive  # noqa: F401
    except ImportError:
        return False
    return True


def simple_clip(config, frames: int, seed: int) -> Clip:
    """A stand-in for SynthDrive: a textured road plane seen by a camera driving forward."""
    H, W = config.height, config.width
    g = torch.Generator().manual_seed(seed)
    f = 1.2 * W
    v = torch.arange(H, dtype=torch.float32)[:, None].expand(H, W)
    horizon = (H - 1) / 2
    depth = torch.where(v > horizon + 0.5, 1.65 * f / (v - horizon).clamp_min(0.5), torch.zeros_like(v)).clamp(max=79)
    images = (torch.rand(frames, 3, H, W, generator=g) * 255).round()
    poses = torch.stack([se3_exp(torch.tensor([0.0, 0.0, -1.0 * i, 0.0, 0.0, 0.0])) for i in range(frames)])
    dynamic = torch.zeros(H, W, dtype=torch.bool)
    dynamic[-H // 4:, : W // 5] = True
    return Clip(images=images, intrinsics=torch.tensor([f, f, (W - 1) / 2, horizon]), poses=poses, depth=depth,
                depth_dense=depth, dynamic=dynamic)


@pytest.fixture
def clip_source(monkeypatch):
    """SynthDrive when it exists; otherwise the stand-in, so the demo's own logic is still tested."""
    if not _synthdrive_available():
        monkeypatch.setattr(demo_cmd, "make_clip", simple_clip)
    return "synthdrive" if _synthdrive_available() else "stand-in"


def test_demo_without_weights_runs_untrained_and_says_so(tmp_path, clip_source, capsys):
    out = tmp_path / "demo_out"
    rc = main(["demo", "--out", str(out), "--checkpoint", str(tmp_path / "missing"), "--iterations", "1",
               "--no-progress", "--device", "cpu"])
    assert rc == 0
    captured = capsys.readouterr()
    stdout = captured.out.splitlines()
    assert stdout[0] == f"open {out / 'index.html'}"
    assert any("error_abs_rel.png" in line for line in stdout) and any("metrics.json" in line for line in stdout)
    assert "UNTRAINED" in captured.err and "missing.safetensors" in captured.err
    page = (out / "index.html").read_text()
    assert "UNTRAINED" in page and "Ground-truth comparison" in page and "AUSE" in page
    summary = json.loads((out / "summary.json").read_text())
    kf = summary["keyframes"][0]["dir"]
    for rel in ("ground_truth/error_abs_rel.png", "ground_truth/sparsification.png", "ground_truth/depth_gt_color.png",
                f"{kf}/depth.png", f"{kf}/points.ply", f"{kf}/sigma_color.png", "trajectory_kitti.txt"):
        assert (out / rel).is_file(), rel

    # the metrics file agrees with an independent computation from the written maps
    metrics = json.loads((out / "metrics.json").read_text())
    pred = np.load(out / kf / "depth.npy").astype(np.float64)
    gt = np.load(out / "ground_truth" / "depth_gt.npy").astype(np.float64)
    valid = (gt > 1e-3) & (gt < 80)
    scale = np.median(gt[valid] / pred[valid])
    aligned = np.clip(pred * scale, 1e-3, 80)
    abs_rel = np.mean(np.abs(aligned[valid] - gt[valid]) / gt[valid])
    assert metrics["depth"]["scale"] == pytest.approx(scale, rel=1e-5)
    assert metrics["depth"]["median"]["abs_rel"] == pytest.approx(abs_rel, rel=1e-5)
    assert set(metrics["sparsification"]) == {"sigma", "entropy"}
    assert len(metrics["poses"]["per_frame"]) == 4
    assert summary["kind"] == "demo" and summary["model"]["trained"] is False


def test_demo_replaces_its_own_folder_but_nothing_else(tmp_path, clip_source, capsys):
    args = ["demo", "--checkpoint", str(tmp_path / "missing"), "--iterations", "1", "--no-progress",
            "--frames", "3", "--device", "cpu"]
    out = tmp_path / "demo_out"
    assert main(args + ["--out", str(out)]) == 0
    first = (out / "summary.json").read_text()
    assert main(args + ["--out", str(out), "--seed", "1"]) == 0
    assert (out / "summary.json").read_text() != first
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    capsys.readouterr()
    assert main(args + ["--out", str(other)]) == 2
    assert "not a previous demo output" in capsys.readouterr().err
    assert sorted(p.name for p in other.iterdir()) == ["notes.txt"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_demo_with_a_checkpoint(tmp_path, clip_source, capsys):
    from deepv2cd.models import DeepV2cD, ModelConfig

    torch.manual_seed(1)
    ckpt = tmp_path / "small"
    DeepV2cD(dataclasses.replace(ModelConfig.preset("cpu"), height=32, width=96, frames=3)).save(ckpt)
    out = tmp_path / "demo_out"
    assert main(["demo", "--out", str(out), "--checkpoint", str(ckpt), "--iterations", "1", "--no-progress",
                 "--device", "cpu"]) == 0
    assert "warning" not in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["model"]["trained"] is True and summary["input"]["frames"] == 3
    assert np.load(out / summary["keyframes"][0]["dir"] / "depth.npy").shape == (32, 96)
    assert "UNTRAINED" not in (out / "index.html").read_text()


class OracleModel:
    """Answers with the clip's own ground truth: a demo run on it must report (near) zero errors."""

    def __init__(self, clip: Clip, config):
        self.clip, self.config = clip, config

    def predict(self, images, intrinsics, iterations=None, keyframe=0, mode="keyframe"):
        from deepv2cd.geometry import se3_inverse

        images = torch.as_tensor(images)[0]
        # which clip frame each input frame is, by content
        ids = [int(torch.stack([(self.clip.images[j] - im).abs().sum() for j in range(len(self.clip.images))]).argmin())
               for im in images]
        g = self.clip.poses.double()
        poses = torch.stack([g[j] @ se3_inverse(g[ids[keyframe]]) for j in ids]).float()[None]
        depth = self.clip.depth_dense.clamp_min(1.0)[None]  # sky (0) gets some depth: it is not evaluated
        return type("P", (), {"depth": depth, "sigma": 0.1 * depth, "entropy": torch.log(depth),
                              "confidence": None, "poses": poses})()


def test_demo_on_the_ground_truth_reports_no_error(tmp_path, clip_source, monkeypatch):
    from deepv2cd.models import ModelConfig

    config = dataclasses.replace(ModelConfig.preset("cpu"), height=32, width=96)
    clip = demo_cmd.make_clip(config, 5, 0)
    assert clip.images.shape[-2:] == (32, 96)
    monkeypatch.setattr(demo_cmd, "make_clip", lambda cfg, frames, seed: clip)
    monkeypatch.setattr(demo_cmd, "build_model", lambda ckpt, device: (OracleModel(clip, config), True, "oracle", []))
    out = tmp_path / "demo_out"
    assert main(["demo", "--out", str(out), "--no-progress", "--device", "cpu"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["depth"]["median"]["abs_rel"] < 1e-6 and metrics["depth"]["scale"] == pytest.approx(1.0)
    for frame in metrics["poses"]["per_frame"]:
        assert frame["rot_deg"] < 1e-3 and frame["trans_m"] < 1e-4
    # the trajectory file is in time order, first frame at the origin, and matches the true path
    from deepv2cd.io import read_poses_kitti

    order = clip.meta.get("frame_ids", list(range(5))) if isinstance(clip.meta, dict) else list(range(5))
    g = clip.poses.double()[torch.argsort(torch.tensor(order))]
    assert torch.allclose(read_poses_kitti(out / "trajectory_kitti.txt"), g @ torch.linalg.inv(g[0]), atol=1e-4)
