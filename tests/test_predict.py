"""The sliding-window runner, trajectory chaining, consistency checks and ``deepv2cd predict``."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from PIL import Image

import deepv2cd.commands.predict as predict_cmd
from deepv2cd.cli import main
from deepv2cd.geometry import se3_exp, se3_inverse
from deepv2cd.io import read_depth_png, read_ply, read_poses_kitti, read_poses_tum
from deepv2cd.predict import (
    Window,
    camera_motion,
    chain_trajectory,
    photometric_error,
    plan_windows,
    predict_sequence,
    run_windows,
)

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "data" / "real"
SHIPPED = ROOT / "weights" / "deepv2cd-driving"
SHIPPED_INDOOR = ROOT / "weights" / "deepv2cd-indoor"
HAVE_SHIPPED = SHIPPED.with_name(SHIPPED.name + ".safetensors").is_file()


def _synthdrive():
    try:
        from deepv2cd.data.synthdrive import SynthDrive
    except ImportError:
        return None
    return SynthDrive


SynthDrive = _synthdrive()


def trajectory(n: int, seed: int = 0) -> torch.Tensor:
    """World-to-camera poses of a camera driving forward (about 1 m a frame) with some yaw and jitter."""
    g = torch.Generator().manual_seed(seed)
    poses = [torch.eye(4, dtype=torch.float64)]
    for _ in range(n - 1):
        step = torch.tensor([0.05, 0.01, -1.0, 0.005, 0.03, 0.002], dtype=torch.float64)
        step = step + 0.02 * torch.randn(6, generator=g, dtype=torch.float64)
        poses.append(se3_exp(step) @ poses[-1])
    return torch.stack(poses)


class FakeModel:
    """Follows ``DeepV2cD.predict``'s contract. A frame's index is read from its top-left red value
    (index * 10); the poses returned are those of ``truth`` relative to the keyframe."""

    def __init__(self, height=24, width=40, frames=5, truth=None, sigma=True, fail=False):
        self.config = SimpleNamespace(height=height, width=width, frames=frames, iterations=2,
                                      uncertainty_head=sigma, min_depth=1.0, max_depth=80.0)
        self.truth, self.sigma, self.fail, self.calls = truth, sigma, fail, []

    def to(self, device):
        return self

    def eval(self):
        return self

    def predict(self, images, intrinsics, iterations=None, keyframe=0, mode="keyframe"):
        if self.fail:
            raise ValueError("model failed on purpose")
        images = torch.as_tensor(images).float()
        images = images[None] if images.dim() == 4 else images
        B, n, _, H, W = images.shape
        self.calls.append((B, n, keyframe, mode, iterations))
        ids = (images[:, :, 0, 0, 0] / 10).round().long()
        rows = torch.linspace(0, 1, H, dtype=torch.float32)[:, None].expand(H, W)
        depth = (3.0 + 20.0 * (1 - rows)[None] + ids[:, keyframe, None, None]).clone()
        poses = torch.eye(4).repeat(B, n, 1, 1)
        if self.truth is not None:
            for b in range(B):
                key = self.truth[ids[b, keyframe]]
                for i in range(n):
                    poses[b, i] = (self.truth[ids[b, i]] @ se3_inverse(key)).float()
        return SimpleNamespace(depth=depth, sigma=0.1 * depth if self.sigma else None,
                               entropy=torch.log1p(depth), confidence=None, poses=poses)


def write_frames(folder: Path, n: int, size=(24, 40), intrinsics="30 30 19.5 11.5") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    for i in range(n):
        img = rng.integers(0, 256, (*size, 3)).astype(np.uint8)
        img[0, 0, 0] = 10 * i
        Image.fromarray(img).save(folder / f"{i:03d}.png")
    if intrinsics:
        (folder / "intrinsics.txt").write_text(intrinsics)
    return folder


@pytest.fixture
def fake_checkpoint(tmp_path, monkeypatch):
    """A checkpoint path that exists, and ``load_model`` answering with the given fake."""
    ckpt = tmp_path / "ckpt"
    ckpt.with_name("ckpt.safetensors").write_bytes(b"")
    ckpt.with_name("ckpt.json").write_text("{}")

    def use(model):
        monkeypatch.setattr(predict_cmd, "load_model", lambda path, device: model)
        return str(ckpt)

    return use


# --- windows and chaining ---------------------------------------------------------------------------


def test_keyframe_parallax_takes_the_neighbour_that_moves_most():
    from deepv2cd.predict import keyframe_parallax

    depth = torch.full((12, 16), 10.0)
    K = torch.tensor([100.0, 100.0, 7.5, 5.5])
    poses = torch.eye(4).repeat(3, 1, 1)
    poses[0, 0, 3], poses[2, 0, 3] = 0.1, -0.3  # keyframe in the middle: its neighbours 0.1 and 0.3 m away
    assert keyframe_parallax(depth, poses, K, keyframe=1) == pytest.approx(100.0 * 0.3 / 10.0, rel=1e-6)
    assert keyframe_parallax(depth, torch.eye(4).repeat(3, 1, 1), K, keyframe=1) == 0.0


def test_window_turn_is_the_largest_turn_between_consecutive_frames():
    from deepv2cd.commands.predict import TURN_WARNING_DEG, turn_warning
    from deepv2cd.predict import window_turn

    # world-to-camera poses turning 4, then 9 more degrees about y, then 3 about x
    angles = [(0.0, 0.0), (0.0, 4.0), (0.0, 13.0)]
    xi = torch.zeros(4, 6, dtype=torch.float64)
    for i, (ax, ay) in enumerate(angles):
        xi[i, 3], xi[i, 4] = math.radians(ax), math.radians(ay)
    xi[3, 3], xi[3, 4] = math.radians(3.0), math.radians(13.0)  # the last step: about 3 degrees, about an axis near x
    g = se3_exp(xi)
    expected = max(float(torch.rad2deg(torch.arccos(((g[i + 1] @ torch.linalg.inv(g[i]))[:3, :3].trace() - 1) / 2)))
                   for i in range(3))
    assert window_turn(g) == pytest.approx(expected, abs=1e-9)
    assert window_turn(g[:2]) == pytest.approx(4.0, abs=1e-9) and window_turn(g[:1]) == 0.0

    calm = [{"name": "a", "stats": {"turn_deg": 3.0}}, {"name": "b", "stats": {}}]
    assert turn_warning(calm) is None
    wild = calm + [{"name": "c", "stats": {"turn_deg": TURN_WARNING_DEG + 5}}]
    message = turn_warning(wild)
    assert message.startswith("1 of 3 keyframe(s) (c)") and f"{TURN_WARNING_DEG + 5:.0f} degrees" in message
    # a turn the five-point poses gave every neighbour of the window is theirs, not the networks'
    posed = {"name": "c", "window": [4, 5, 6], "stats": {"turn_deg": TURN_WARNING_DEG + 5, "five_point_frames": 2}}
    assert turn_warning(calm + [posed]) is None
    assert turn_warning(calm + [{**posed, "stats": {**posed["stats"], "five_point_frames": 1}}]) is not None


def test_plan_windows():
    assert plan_windows(4, frames=5) == [Window((0, 1, 2, 3), 0)]
    assert plan_windows(4, frames=5, keyframe=2) == [Window((0, 1, 2, 3), 2)]
    w = plan_windows(11, frames=5, stride=2)
    assert [x.keyframe for x in w] == [0, 2, 4, 6, 8, 10]
    assert all(len(x.indices) == 5 and x.keyframe in x.indices for x in w)
    assert w[2].indices == (2, 3, 4, 5, 6) and w[2].position == 2  # centred inside the sequence
    assert w[0].indices == (0, 1, 2, 3, 4) and w[-1].indices == (6, 7, 8, 9, 10)  # shifted at the ends
    assert plan_windows(11, frames=5, keyframe=9) == [Window((6, 7, 8, 9, 10), 9)]
    with pytest.raises(ValueError, match="stride: 4 is too large"):
        plan_windows(20, frames=5, stride=4)
    with pytest.raises(ValueError, match="frames"):
        plan_windows(5, frames=1)


def test_chain_trajectory_recovers_the_true_path():
    G = trajectory(13)
    windows = plan_windows(13, frames=5, stride=2) + []
    rel = [(w, torch.stack([G[i] @ se3_inverse(G[w.keyframe]) for i in w.indices])) for w in windows]
    frames, poses = chain_trajectory(rel)
    assert frames == list(range(13))
    expected = G @ torch.linalg.inv(G[0])  # first frame at the origin
    assert torch.allclose(poses, expected, atol=1e-9)
    # windows of 4 frames, stride 2: the next keyframe is only reached through its own window
    w4 = plan_windows(13, frames=4, stride=2)
    assert any(b.keyframe not in a.indices for a, b in zip(w4, w4[1:]))
    rel4 = [(w, torch.stack([G[i] @ se3_inverse(G[w.keyframe]) for i in w.indices])) for w in w4]
    assert torch.allclose(chain_trajectory(rel4)[1], expected, atol=1e-9)


def _windows_off_by(G: torch.Tensor, windows, E: torch.Tensor) -> list:
    """Each window's poses, its view of the next keyframe off by ``E`` (step ``E S``) and its view of the
    previous one off the other way (the step it implies: ``inv(E) S``)."""
    rel = []
    for n, w in enumerate(windows):
        poses = [G[i] @ se3_inverse(G[w.keyframe]) for i in w.indices]
        if n + 1 < len(windows):
            i = w.indices.index(windows[n + 1].keyframe)
            poses[i] = E @ poses[i]
        if n > 0:
            i = w.indices.index(windows[n - 1].keyframe)
            poses[i] = poses[i] @ E  # inv(S) E = inv(inv(E) S)
        rel.append((w, torch.stack(poses)))
    return rel


def test_chain_trajectory_takes_the_step_halfway_between_the_two_windows_that_measure_it():
    """Windows w and w+1 both see keyframes k_w and k_{w+1}. Where one window's step is off by a small
    motion E and the other's by its inverse, the halfway step is the true one (exactly for a shift,
    to second order for a turn); either window's alone is off by E at every keyframe after it."""
    G = trajectory(9)
    windows = plan_windows(9, frames=5, stride=2)
    keyframes = [w.keyframe for w in windows]
    expected = (G @ torch.linalg.inv(G[0]))[keyframes]
    shift = se3_exp(torch.tensor([0.03, -0.02, 0.05, 0.0, 0.0, 0.0], dtype=torch.float64))
    _, poses = chain_trajectory(_windows_off_by(G, windows, shift))
    assert torch.allclose(poses[keyframes], expected, atol=1e-9)
    turn = se3_exp(torch.tensor([0.0, 0.0, 0.0, 0.004, -0.006, 0.003], dtype=torch.float64))
    _, poses = chain_trajectory(_windows_off_by(G, windows, turn))
    one_window = [torch.eye(4, dtype=torch.float64)]  # the forward steps alone, each E off
    for a, b in zip(keyframes, keyframes[1:]):
        one_window.append(turn @ G[b] @ se3_inverse(G[a]) @ one_window[-1])
    one_window = torch.stack(one_window)
    error = (poses[keyframes][:, :3, 3] - expected[:, :3, 3]).norm(dim=1).max()
    assert error < 0.02 * (one_window[:, :3, 3] - expected[:, :3, 3]).norm(dim=1).max(), error


def test_run_windows_batches_alike_windows_and_matches_single_calls():
    G = trajectory(9)
    frames = torch.rand(9, 3, 8, 12) * 255
    frames[:, 0, 0, 0] = torch.arange(9) * 10.0
    K = torch.tensor([10.0, 10.0, 5.5, 3.5])
    windows = plan_windows(9, frames=5, stride=2)
    single, batched = FakeModel(truth=G), FakeModel(truth=G)
    a = list(run_windows(single, frames, K, windows))
    b = list(run_windows(batched, frames, K, windows, batch_size=4, mode="global", iterations=3))
    assert len(single.calls) == 5 and len(batched.calls) < 5 and batched.calls[0][3:] == ("global", 3)
    for x, y in zip(a, b):
        assert x.window == y.window and torch.equal(x.depth, y.depth) and torch.allclose(x.poses, y.poses)
        assert torch.equal(x.image, frames[x.window.keyframe])


def test_photometric_error_is_zero_for_the_true_geometry():
    # A fronto-parallel textured plane at Z = 8 m; the neighbour's camera is 0.4 m to the right, so
    # its image is the keyframe's shifted by fx * 0.4 / 8 = 2 pixels.
    H, W, Z, b, fx = 16, 48, 8.0, 0.4, 40.0
    u = torch.arange(W, dtype=torch.float32)
    texture = lambda x: 128 + 100 * torch.sin(x / 3.0)  # noqa: E731
    key = texture(u).expand(3, H, W)
    neighbour = texture(u + fx * b / Z).expand(3, H, W)
    images = torch.stack([key, neighbour])
    poses = torch.eye(4).repeat(2, 1, 1)
    poses[1, 0, 3] = -b  # world-to-camera of a camera centred at x = +b
    K = torch.tensor([fx, fx, (W - 1) / 2, (H - 1) / 2])
    err = photometric_error(images, torch.full((H, W), Z), poses, K, keyframe=0)
    assert err["predicted"] < 1e-3 < 10.0 < err["identity"]
    assert err["constant_depth"] < 1e-3 and 0.9 < err["valid_fraction"] < 1.0
    wrong = photometric_error(images, torch.full((H, W), Z / 2), poses, K, keyframe=0)
    assert wrong["predicted"] > 10.0


def test_camera_motion_reads_forward_motion_as_axial():
    poses = torch.eye(4).repeat(3, 1, 1)
    poses[0, 2, 3] = 1.5  # a camera 1.5 m behind the keyframe
    poses[2, :3, :] = se3_exp(torch.tensor([0.0, 0.0, -1.0, 0.0, 0.1, 0.0]))[:3, :]
    m = camera_motion(poses, keyframe=1)
    assert [x["frame"] for x in m] == [0, 2]
    assert m[0]["axial"] == pytest.approx(1.0) and m[0]["distance"] == pytest.approx(1.5)
    assert m[1]["rotation_deg"] == pytest.approx(np.rad2deg(0.1), rel=1e-4) and m[1]["axial"] > 0.99


# --- the command ------------------------------------------------------------------------------------


def test_predict_writes_every_output(tmp_path, fake_checkpoint, capsys):
    inp = write_frames(tmp_path / "clip", 5)
    model = FakeModel(truth=trajectory(5))
    out = tmp_path / "out"
    rc = main(["predict", "--checkpoint", fake_checkpoint(model), "--input", str(inp), "--out", str(out),
               "--keep", "80", "--no-progress"])
    assert rc == 0
    assert capsys.readouterr().out.splitlines()[0] == f"open {out / 'index.html'}"
    kf = out / "kf_000000"
    for name in ("image.png", "depth.png", "depth.npy", "depth_color.png", "sigma.npy", "sigma_color.png",
                 "entropy.npy", "entropy_color.png", "points.ply", "poses_kitti.txt", "poses_tum.txt"):
        assert (kf / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    depth = np.load(kf / "depth.npy")
    assert np.abs(read_depth_png(kf / "depth.png") - depth).max() <= 5e-4 + 1e-6
    kept = summary["keyframes"][0]["stats"]["points"]
    assert read_ply(kf / "points.ply")["x"].size == round(0.8 * depth.size) == kept
    assert model.calls[0][:3] == (1, 5, 0)  # one clip of all five frames, the first file as keyframe
    page = (out / "index.html").read_text()
    assert "kf_000000/points.ply" in page and "trajectory_kitti.txt" in page
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]


def test_a_camera_that_does_not_move_is_a_recorded_warning(tmp_path, fake_checkpoint, capsys):
    inp = write_frames(tmp_path / "clip", 5)
    still = torch.eye(4, dtype=torch.float64).repeat(5, 1, 1)
    for truth, warned in ((still, True), (trajectory(5), False)):
        out = tmp_path / f"out{warned}"
        assert main(["predict", "--checkpoint", fake_checkpoint(FakeModel(truth=truth)), "--input", str(inp),
                     "--out", str(out), "--no-progress"]) == 0
        summary = json.loads((out / "summary.json").read_text())
        stats = summary["keyframes"][0]["stats"]
        assert (stats["parallax_px"] == 0.0) == warned and (stats["parallax_px"] > 1.0) != warned
        hits = [w for w in summary["warnings"] if "the camera hardly moved" in w]
        assert bool(hits) == warned, summary["warnings"]
        assert ("the camera hardly moved" in capsys.readouterr().err) == warned


def test_model_without_uncertainty_head_keeps_points_by_entropy(tmp_path, fake_checkpoint):
    inp = write_frames(tmp_path / "clip", 3)
    out = tmp_path / "out"
    assert main(["predict", "--checkpoint", fake_checkpoint(FakeModel(sigma=False)), "--input", str(inp), "--out",
                 str(out), "--keep", "25", "--ascii-ply", "--no-progress"]) == 0
    kf = out / "kf_000000"
    assert not (kf / "sigma.npy").exists() and not (kf / "sigma_color.png").exists()
    entropy = np.load(kf / "entropy.npy")
    ply = read_ply(kf / "points.ply")
    assert ply["x"].size == round(0.25 * entropy.size)
    # the fake's entropy grows with depth, so the most certain quarter is the nearest: the lowest rows
    assert ply["z"].max() <= np.sort(np.load(kf / "depth.npy").ravel())[ply["x"].size - 1] + 1e-5
    assert "(the 25% most certain by entropy)" in (out / "index.html").read_text()


def test_long_input_slides_windows_and_chains_one_trajectory(tmp_path, fake_checkpoint):
    G = trajectory(12, seed=3)
    inp = write_frames(tmp_path / "seq", 12)
    model = FakeModel(truth=G)
    out = tmp_path / "out"
    assert main(["predict", "--checkpoint", fake_checkpoint(model), "--input", str(inp), "--out", str(out),
                 "--frames", "5", "--stride", "2", "--batch-size", "3", "--no-progress"]) == 0
    assert sorted(p.name for p in out.glob("kf_*")) == [f"kf_{k:06d}" for k in range(0, 12, 2)]
    poses = read_poses_kitti(out / "trajectory_kitti.txt")
    assert torch.allclose(poses, G @ torch.linalg.inv(G[0]), atol=1e-5)
    stamps, tum = read_poses_tum(out / "trajectory_tum.txt")
    assert np.allclose(stamps, np.arange(12)) and torch.allclose(tum, poses, atol=1e-6)
    # every keyframe's own file: its window's poses, keyframe = identity
    window = json.loads((out / "summary.json").read_text())["keyframes"][3]
    local = read_poses_kitti(out / window["dir"] / "poses_kitti.txt")
    expected = torch.stack([G[i] @ se3_inverse(G[window["frame"]]) for i in window["window"]])
    assert torch.allclose(local, expected, atol=1e-5)


def test_predict_undistorts_a_lens_given_beside_the_intrinsics(tmp_path, fake_checkpoint):
    from deepv2cd.geometry.distortion import inner_intrinsics

    inp = write_frames(tmp_path / "clip", 3)
    (inp / "distortion.txt").write_text("0.2 -0.1 0 0 0\n")
    out = tmp_path / "out"
    assert main(["predict", "--checkpoint", fake_checkpoint(FakeModel(truth=trajectory(3))), "--input", str(inp),
                 "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())["input"]
    assert summary["distortion"] == [0.2, -0.1, 0.0, 0.0, 0.0]
    # a pincushion lens: the pinhole camera that sees the frame everywhere has a longer focal length
    expected = inner_intrinsics((24, 40), [30.0, 30.0, 19.5, 11.5], [0.2, -0.1, 0, 0, 0])
    assert summary["intrinsics"][0] == pytest.approx(float(expected[0]), rel=1e-4) and summary["intrinsics"][0] > 30


def test_bad_input_gives_one_line_and_leaves_nothing(tmp_path, fake_checkpoint, capsys):
    ckpt = fake_checkpoint(FakeModel())
    (tmp_path / "empty").mkdir()
    single = write_frames(tmp_path / "single", 1)
    mixed = write_frames(tmp_path / "mixed", 3)
    Image.fromarray(np.zeros((10, 40, 3), np.uint8)).save(mixed / "009.png")
    broken = write_frames(tmp_path / "broken", 3)
    (broken / "001.png").write_bytes(b"garbage")
    badk = write_frames(tmp_path / "badk", 3, intrinsics="1 2 three 4")
    good = write_frames(tmp_path / "good", 3)
    video = tmp_path / "empty.mp4"
    video.write_bytes(b"")
    text_video = tmp_path / "notes.mp4"
    text_video.write_text("a text file, not a video\n")
    cases = [
        (["--input", str(good), "--intrinsics", "-5,5,5,5"], "fx and fy must be finite and positive"),
        (["--input", str(text_video)], "notes.mp4: not a readable video ("),
        (["--input", str(tmp_path / "empty")], "no image files"),
        (["--input", str(single)], "only one frame"),
        (["--input", str(mixed)], "009.png: frame size"),
        (["--input", str(broken)], "001.png: unreadable image"),
        (["--input", str(video)], "empty.mp4"),
        (["--input", str(badk)], "intrinsics.txt: malformed intrinsics"),
        (["--input", str(good), "--intrinsics", "1,2"], "intrinsics: malformed intrinsics"),
        (["--input", str(good), "--intrinsics", str(tmp_path / "cam.txt")], "cam.txt: no such intrinsics file"),
        (["--input", str(good), "--intrinsics", "50,50,20,10", "--distortion", "0.1"], "malformed distortion"),
        (["--input", str(good), "--intrinsics", "50,50,20,10", "--distortion", str(tmp_path / "lens.txt")],
         "lens.txt: no such distortion file"),
        (["--input", str(broken), "--checkpoint", str(tmp_path / "missing")], "missing.safetensors"),
        (["--input", str(badk), "--keep", "101"], "--keep"),
    ]
    out = tmp_path / "out"
    for extra, message in cases:
        args = ["predict", "--checkpoint", ckpt, "--out", str(out), "--no-progress"] + extra
        assert main(args) == 2, extra
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0] and err[0].startswith("deepv2cd predict: error:"), (extra, err)
        assert not out.exists()
    # a failure in the middle of the work leaves no folder behind either
    fails = fake_checkpoint(FakeModel(fail=True))
    assert main(["predict", "--checkpoint", fails, "--input", str(write_frames(tmp_path / "ok", 3)), "--out",
                 str(out), "--no-progress"]) == 2
    assert "model failed on purpose" in capsys.readouterr().err
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]
    # an existing folder is kept unless --overwrite
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["predict", "--checkpoint", ckpt, "--input", str(tmp_path / "ok"), "--out", str(out)]) == 2
    assert (out / "keep.txt").read_text() == "mine"


# --- a real (untrained) model ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    from deepv2cd.models import DeepV2cD, ModelConfig

    torch.manual_seed(0)
    config = dataclasses.replace(ModelConfig.preset("cpu"), height=32, width=96, iterations=1)
    path = tmp_path_factory.mktemp("ckpt") / "tiny"
    DeepV2cD(config).save(path, record={"steps": 0})
    return path


def test_refine_poses_option_reaches_the_model_and_the_summary(tmp_path, tiny_checkpoint, fake_checkpoint, capsys):
    inp = write_frames(tmp_path / "clip", 3, size=(32, 96), intrinsics="60 60 47.5 15.5")
    summaries, poses = {}, {}
    for flag in ("--refine-poses", "--no-refine-poses"):
        out = tmp_path / flag
        assert main(["predict", "--checkpoint", str(tiny_checkpoint), "--input", str(inp), "--out", str(out),
                     "--no-progress", "--device", "cpu", flag]) == 0
        summaries[flag] = json.loads((out / "summary.json").read_text())["options"]["pose_refinement"]
        poses[flag] = read_poses_kitti(out / "trajectory_kitti.txt")
    assert summaries == {"--refine-poses": True, "--no-refine-poses": False}
    assert not np.allclose(poses["--refine-poses"], poses["--no-refine-poses"], atol=1e-6)
    # larger frames (100 x 300) are read at twice the network's size where the poses are aligned
    # (refinement_scale 2; the depth written there too), at the network's size without the refinement
    big = write_frames(tmp_path / "big", 3, size=(100, 300), intrinsics="190 190 149.5 49.5")
    for flag, source, size in (("--refine-poses", "network", (64, 192)), ("--no-refine-poses", "network", (32, 96)),
                               ("--no-refine-poses", "five-point", (32, 96))):
        out = tmp_path / f"big{flag}{source}"
        assert main(["predict", "--checkpoint", str(tiny_checkpoint), "--input", str(big), "--out", str(out),
                     "--no-progress", "--device", "cpu", flag, "--pose-source", source]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["input"]["size"] == list(size) and summary["options"]["pose_source"] == source
        # the five-point poses match the frames at their own size, read a second time
        assert summary["options"]["match_size"] == ([100, 300] if source == "five-point" else None)
        assert np.load(out / "kf_000000" / "depth.npy").shape == size
        # random frames give no reliable match: the network's poses stay, and the summary says so
        assert summary["keyframes"][0]["stats"].get("five_point_frames") == (0 if source == "five-point" else None)
    # --refinement-scale overrides the model's: 1.5 x the network's 32 x 96 is 48 x 144, and the
    # summary says which scale aligned the poses
    out = tmp_path / "big-x1.5"
    assert main(["predict", "--checkpoint", str(tiny_checkpoint), "--input", str(big), "--out", str(out),
                 "--no-progress", "--device", "cpu", "--refine-poses", "--refinement-scale", "1.5",
                 "--pose-source", "network"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["input"]["size"] == [48, 144] and summary["options"]["refinement_scale"] == 1.5
    assert np.load(out / "kf_000000" / "depth.npy").shape == (48, 144)
    for bad in ("0.5", "inf", "nan"):
        capsys.readouterr()
        rc = main(["predict", "--checkpoint", str(tiny_checkpoint), "--input", str(big), "--out",
                   str(tmp_path / f"bad{bad}"), "--no-progress", "--refinement-scale", bad])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and "--refinement-scale: expected a finite number >= 1" in err[-1], err
        assert not (tmp_path / f"bad{bad}").exists()
    # a model without the refinement refuses the option in one line instead of ignoring it
    capsys.readouterr()
    rc = main(["predict", "--checkpoint", fake_checkpoint(FakeModel(truth=trajectory(3))), "--input", str(inp),
               "--out", str(tmp_path / "fake"), "--no-progress", "--refine-poses"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "photometric pose refinement" in err[-1] and "Traceback" not in "".join(err)


@pytest.mark.skipif(not REAL.is_dir(), reason=f"real demo clips not found at {REAL}")
@pytest.mark.parametrize("clip", ["kitti_0", "kitti_1", "nyu_0", "scannet_0"])
def test_predict_runs_on_the_real_clips(tmp_path, tiny_checkpoint, clip, capsys):
    out = tmp_path / clip
    assert main(["predict", "--checkpoint", str(tiny_checkpoint), "--input", str(REAL / clip), "--out", str(out),
                 "--no-progress", "--device", "cpu"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    n = len(list((REAL / clip).glob("*.png")))
    assert summary["input"]["frames"] == n and len(summary["keyframes"]) == 1
    assert summary["input"]["intrinsics_source"].endswith("intrinsics.txt")
    depth = np.load(out / "kf_000000" / "depth.npy")
    assert depth.shape == (32, 96) and np.isfinite(depth).all() and (depth > 0).all()
    # the five-point poses match the frames read again as large as they allow in the model's 3:1
    # aspect: 6 x 32 = 192 rows for the KITTI clips, 640 / 96 = 6.7 x the network's size indoors
    assert summary["options"]["match_size"] == ([192, 576] if clip.startswith("kitti") else [213, 640])
    assert read_poses_kitti(out / "trajectory_kitti.txt").shape == (n, 4, 4)


def test_predict_on_a_video_with_a_real_model(tmp_path, tiny_checkpoint, capsys):
    import imageio.v3 as iio

    frames = np.stack([np.roll(np.tile(np.linspace(0, 255, 64, dtype=np.uint8)[None, :, None], (48, 1, 3)),
                               2 * i, axis=1) for i in range(8)])
    video = tmp_path / "drive.mp4"
    try:
        iio.imwrite(video, frames, plugin="FFMPEG", fps=5)
    except Exception as exc:
        pytest.skip(f"cannot write a test video with imageio-ffmpeg: {exc}")
    out = tmp_path / "out"
    assert main(["predict", "--checkpoint", str(tiny_checkpoint), "--input", str(video), "--out", str(out),
                 "--frames", "4", "--stride", "2", "--no-progress", "--device", "cpu"]) == 0
    assert "warning:" in capsys.readouterr().err  # the guessed intrinsics are announced
    summary = json.loads((out / "summary.json").read_text())
    assert [k["frame"] for k in summary["keyframes"]] == [0, 2, 4, 6]
    assert summary["input"]["intrinsics_source"] == "guess" and summary["warnings"]
    stamps, poses = read_poses_tum(out / "trajectory_tum.txt")
    assert np.allclose(stamps, np.arange(8) / 5.0) and poses.shape == (8, 4, 4)
    assert torch.allclose(poses[0], torch.eye(4, dtype=torch.float64), atol=1e-9)


def _shipped_prediction(clip: str, weights: Path = SHIPPED):
    from deepv2cd.data import ImageFolder
    from deepv2cd.models import DeepV2cD

    model = DeepV2cD.from_pretrained(weights)
    folder = ImageFolder(REAL / clip, size=(model.config.height, model.config.width))
    images = folder.images()
    pred = model.predict(images, folder.intrinsics, keyframe=0)
    return folder, images, pred


@pytest.mark.skipif(not REAL.is_dir(), reason=f"real demo clips not found at {REAL}")
@pytest.mark.parametrize("clip, weights", [("kitti_0", SHIPPED), ("kitti_1", SHIPPED), ("nyu_0", SHIPPED_INDOOR),
                                           ("scannet_0", SHIPPED_INDOOR)])
def test_shipped_models_are_photometrically_consistent_on_real_clips(clip, weights):
    """Each clip with the model made for it: driving for KITTI, indoor for NYU and ScanNet."""
    if not weights.with_name(weights.name + ".safetensors").is_file():
        pytest.skip(f"shipped checkpoint {weights}.safetensors not trained yet")
    folder, images, pred = _shipped_prediction(clip, weights)
    err = photometric_error(images, pred.depth[0], pred.poses[0], folder.intrinsics, keyframe=0)
    assert err["predicted"] < err["identity"], err


@pytest.mark.skipif(not HAVE_SHIPPED, reason=f"shipped checkpoint {SHIPPED}.safetensors not trained yet")
@pytest.mark.skipif(not REAL.is_dir(), reason=f"real demo clips not found at {REAL}")
@pytest.mark.parametrize("clip", ["kitti_0", "kitti_1"])
def test_shipped_model_drives_along_the_optical_axis_on_kitti(clip):
    _, _, pred = _shipped_prediction(clip)
    motion = camera_motion(pred.poses[0], keyframe=0)
    assert all(m["axial"] > 0.7 for m in motion), motion
    assert all(m["rotation_deg"] < 10.0 for m in motion), motion


@pytest.mark.skipif(not HAVE_SHIPPED, reason=f"shipped checkpoint {SHIPPED}.safetensors not trained yet")
@pytest.mark.skipif(SynthDrive is None, reason="deepv2cd.data.synthdrive.SynthDrive is not available")
def test_shipped_pose_refinement_brings_the_poses_closer_to_the_truth():
    """On rendered clips with known poses the shipped model's refined poses are nearer the truth."""
    from deepv2cd.geometry import relative_pose, rotation_angle
    from deepv2cd.models import DeepV2cD

    model = DeepV2cD.from_pretrained(SHIPPED)
    assert model.config.photometric_refinement  # shipped with it on
    errors = {True: [], False: []}
    for clip in SynthDrive.split("val", frames=5, size=(model.config.height, model.config.width)):
        for refine in (True, False):
            pred = model.predict(clip.images, clip.intrinsics, refine_poses=refine, precision="fp32")
            rel = lambda g: g[1:] @ se3_inverse(g[:1])  # noqa: E731
            errors[refine].append(rotation_angle(relative_pose(rel(clip.poses), rel(pred.poses[0]))))
        if len(errors[True]) == 4:
            break
    on, off = torch.cat(errors[True]).mean(), torch.cat(errors[False]).mean()
    assert on < 0.6 * off, (on, off)


@pytest.mark.skipif(SynthDrive is None, reason="deepv2cd.data.synthdrive.SynthDrive is not available")
def test_synthdrive_pose_file_and_point_cloud(tmp_path, tiny_checkpoint):
    from deepv2cd.models import DeepV2cD

    model = DeepV2cD.from_pretrained(tiny_checkpoint)
    clip = SynthDrive(num_clips=1, frames=4, size=(32, 96), seed=1, gt="dense")[0]
    n = clip.images.shape[0]
    run = predict_sequence(model, clip.images, clip.intrinsics, tmp_path, [Window(tuple(range(n)), 0)],
                           [f"f{i}" for i in range(n)], list(range(n)), keep=70.0, keep_results=True)
    result = run["results"][0]
    kf = tmp_path / run["keyframes"][0]["dir"]
    # the KITTI file reads back as the predicted poses (keyframe-relative and the chained trajectory)
    assert torch.allclose(read_poses_kitti(kf / "poses_kitti.txt"), result.poses, atol=1e-6)
    assert torch.allclose(read_poses_kitti(tmp_path / "trajectory_kitti.txt"), result.poses, atol=1e-6)
    # the cloud: one vertex per kept pixel (70 % lowest sigma) at pi_inv((u, v), Z), computed here by hand
    depth, sigma = result.depth.numpy(), result.sigma.numpy()
    count = round(0.7 * depth.size)
    kept = np.zeros(depth.size, bool)
    kept[np.argsort(sigma.ravel(), kind="stable")[:count]] = True
    v, u = np.nonzero(kept.reshape(depth.shape))
    fx, fy, cx, cy = clip.intrinsics.tolist()
    Z = depth[v, u]
    expected = np.stack([(u - cx) * Z / fx, (v - cy) * Z / fy, Z], 1)
    ply = read_ply(kf / "points.ply")
    assert ply["x"].size == count
    assert np.allclose(np.stack([ply["x"], ply["y"], ply["z"]], 1), expected, rtol=1e-5, atol=1e-5)


def test_a_stretched_aspect_ratio_is_a_recorded_warning_and_crop_avoids_it(tmp_path, fake_checkpoint, capsys):
    inp = write_frames(tmp_path / "tall", 3, size=(60, 40))  # 2:3 frames, a 5:3 model
    model = FakeModel()
    for extra, expected in (([], "stretched to it; --crop"), (["--crop"], "cropped to the centre 40x24 first")):
        out = tmp_path / f"out{len(extra)}"
        rc = main(["predict", "--checkpoint", fake_checkpoint(model), "--input", str(inp), "--out", str(out),
                   "--no-progress", *extra])
        assert rc == 0
        summary = json.loads((out / "summary.json").read_text())
        assert any(expected in w for w in summary["warnings"]), summary["warnings"]
        assert expected in capsys.readouterr().err
        assert summary["input"]["crop"] == ([18, 0, 24, 40] if extra else None)


def test_the_trajectory_is_in_time_order_with_a_middle_keyframe(tmp_path, fake_checkpoint):
    inp = write_frames(tmp_path / "clip", 5)
    truth = trajectory(5)
    out = tmp_path / "out"
    rc = main(["predict", "--checkpoint", fake_checkpoint(FakeModel(truth=truth)), "--input", str(inp),
               "--out", str(out), "--keyframe", "2", "--no-progress"])
    assert rc == 0
    lines = [line.split() for line in (out / "trajectory_frames.txt").read_text().splitlines()[1:]]
    assert [int(index) for _, index, _ in lines] == [0, 1, 2, 3, 4]  # time order, not keyframe first
    kitti = np.loadtxt(out / "trajectory_kitti.txt").reshape(-1, 3, 4)
    assert np.allclose(kitti[0], np.eye(4)[:3], atol=1e-6)  # the first frame, not the keyframe, at the origin
    # the camera moves forward along the path in time order: centres' z grows
    centres_z = [-(p[:, :3].T @ p[:, 3])[2] for p in kitti]
    assert all(b > a for a, b in zip(centres_z, centres_z[1:])) or all(b < a for a, b in zip(centres_z, centres_z[1:]))


def test_model_names_and_the_depth_range_warning(tmp_path, capsys):
    from deepv2cd.commands.predict import SHIPPED_MODELS, range_warning, resolve_model
    from deepv2cd.models import ModelConfig

    with pytest.raises(ValueError, match="give one of them"):
        resolve_model("driving", "x")
    if not (ROOT / (SHIPPED_MODELS["indoor"][0] + ".safetensors")).is_file():
        with pytest.raises(FileNotFoundError, match="--model indoor: weights/deepv2cd-indoor is not in this"):
            resolve_model("indoor", None)
    else:  # found from any folder of an editable install, and it is the 4:3 indoor model
        from deepv2cd.models.checkpoint import load_checkpoint

        path = resolve_model("indoor", None)
        assert path.name == "deepv2cd-indoor"
        config = load_checkpoint(path)[0]
        assert (config.height, config.width, config.min_depth, config.max_depth) == (96, 128, 0.2, 10.0)
    cfg = ModelConfig.preset("cpu")
    driving = Path(SHIPPED_MODELS["driving"][0])
    piled = [{"stats": {"at_range_ends": 0.8}}, {"stats": {"at_range_ends": 0.6}}]
    message = range_warning(piled, driving, cfg)
    assert "70 % of the predicted depth lies at the ends" in message and "--model indoor" in message
    assert range_warning([{"stats": {"at_range_ends": 0.2}}], driving, cfg) is None
    assert "--checkpoint with a model" in range_warning(piled, tmp_path / "mine", cfg)


# --- known poses -------------------------------------------------------------------------------------


def test_known_poses_give_the_depth_network_those_poses_and_come_back(tiny_checkpoint):
    from deepv2cd.models import DeepV2cD

    model = DeepV2cD.from_pretrained(tiny_checkpoint).eval()
    g = torch.Generator().manual_seed(1)
    images = torch.rand(1, 4, 3, 32, 96, generator=g) * 255
    K = torch.tensor([[60.0, 60.0, 47.5, 15.5]])
    G = trajectory(4, seed=5)
    pred = model.predict(images, K, poses=G, keyframe=2, precision="fp32")
    # the poses returned are the ones given, relative to the keyframe, in the caller's order
    assert torch.allclose(pred.poses[0].double(), G @ se3_inverse(G[2]), atol=1e-5)
    # the depth is the depth network's with those poses (keyframe first, metres)
    order = [2, 0, 1, 3]
    ref = model.depth_only(images[:, order], (G @ se3_inverse(G[2]))[None, order].float(), K)
    torch.testing.assert_close(pred.depth, ref.depth[-1].depth / model.config.depth_scale, rtol=1e-4, atol=1e-4)
    own = model.predict(images, K, keyframe=2, precision="fp32")
    assert not torch.allclose(own.depth, pred.depth, atol=1e-3)
    # the same motion seen from another world frame gives the same depth
    moved = G @ se3_exp(torch.tensor([0.3, -2.0, 5.0, 0.1, 0.2, -0.3], dtype=torch.float64))
    torch.testing.assert_close(model.predict(images, K, poses=moved, keyframe=2, precision="fp32").depth,
                               pred.depth, rtol=1e-4, atol=1e-4)


def test_bad_known_poses_are_one_clear_error(tiny_checkpoint):
    from deepv2cd.models import DeepV2cD

    model = DeepV2cD.from_pretrained(tiny_checkpoint).eval()
    images, K = torch.rand(1, 3, 3, 32, 96) * 255, torch.tensor([60.0, 60.0, 47.5, 15.5])
    skewed = trajectory(3).clone()
    skewed[1, 0, 0] = 1.5
    cases = [(trajectory(4), "expected [3, 4, 4]"), (skewed, "rigid motions"),
             (torch.full((3, 4, 4), float("nan")), "finite")]
    for poses, message in cases:
        with pytest.raises(ValueError, match=re.escape(message)):
            model.predict(images, K, poses=poses)
    for option in ({"refine_poses": True}, {"mode": "global"}):
        with pytest.raises(ValueError, match="used as they are"):
            model.predict(images, K, poses=trajectory(3), **option)


def test_predict_with_a_pose_file_keeps_its_trajectory(tmp_path, fake_checkpoint, capsys):
    from deepv2cd.io import save_poses_kitti, save_poses_tum

    G = trajectory(12, seed=4)
    inp = write_frames(tmp_path / "seq", 12)
    model = KnownPosesModel()
    save_poses_kitti(tmp_path / "poses.txt", G)
    out = tmp_path / "out"
    assert main(["predict", "--checkpoint", fake_checkpoint(model), "--input", str(inp), "--out", str(out),
                 "--frames", "5", "--stride", "2", "--every", "2", "--poses", str(tmp_path / "poses.txt"),
                 "--no-progress"]) == 0
    used = G[::2]  # --every 2: frames 0, 2, ..., 10
    assert torch.allclose(read_poses_kitti(out / "trajectory_kitti.txt"), used @ se3_inverse(used[0]), atol=1e-6)
    # each window got the poses of its own frames (file i has pose i)
    assert model.given and all(torch.allclose(given.double(), G[idx], atol=1e-6) for idx, given in model.given)
    summary = json.loads((out / "summary.json").read_text())["options"]
    assert summary["pose_refinement"] is False and summary["poses"].startswith("given: ")
    # a TUM file reads the same
    save_poses_tum(tmp_path / "poses_tum.txt", G)
    out2 = tmp_path / "out_tum"
    assert main(["predict", "--checkpoint", fake_checkpoint(KnownPosesModel()), "--input", str(inp), "--out",
                 str(out2), "--poses", str(tmp_path / "poses_tum.txt"), "--no-progress"]) == 0
    assert torch.allclose(read_poses_kitti(out2 / "trajectory_kitti.txt"), G @ se3_inverse(G[0]), atol=1e-6)
    # bad pose files: one line each, nothing written
    (tmp_path / "short.txt").write_text("\n".join((tmp_path / "poses.txt").read_text().splitlines()[:8]) + "\n")
    (tmp_path / "cols.txt").write_text("1 2 3 4 5\n")
    cases = [(["--poses", str(tmp_path / "short.txt")], "8 poses for the 12 frames"),
             (["--poses", str(tmp_path / "cols.txt")], "expected 12 numbers a line"),
             (["--poses", str(tmp_path / "none.txt")], "no such file"),
             (["--poses", str(tmp_path / "poses.txt"), "--refine-poses"], "--global and --pose-source do not apply"),
             (["--poses", str(tmp_path / "poses.txt"), "--pose-source", "network"], "--pose-source do not apply")]
    for extra, message in cases:
        capsys.readouterr()
        bad = tmp_path / "bad"
        assert main(["predict", "--checkpoint", fake_checkpoint(KnownPosesModel()), "--input", str(inp),
                     "--out", str(bad), "--no-progress", *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert message in err[-1] and "Traceback" not in "".join(err) and not bad.exists()


class KnownPosesModel(FakeModel):
    """A fake that takes known poses and returns them relative to the keyframe, recording each call's."""

    def __init__(self):
        super().__init__()
        self.given = []

    def predict(self, images, intrinsics, iterations=None, keyframe=0, mode="keyframe", poses=None):
        out = super().predict(images, intrinsics, iterations, keyframe, mode)
        ids = (torch.as_tensor(images)[:, :, 0, 0, 0] / 10).round().long()
        for b in range(len(poses)):
            self.given.append((ids[b].tolist(), poses[b]))  # the frames' file indices, the poses given
            out.poses[b] = (poses[b] @ se3_inverse(poses[b, keyframe])).float()
        return out
