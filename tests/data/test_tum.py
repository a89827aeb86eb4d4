"""TUM RGB-D reader: TUM's association rule, the layout's encodings, intrinsics, clear errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from fixtures.tum import SPEED, WALL, write_tum_sequence
from PIL import Image

from deepv2cd.data.tum import TUM_INTRINSICS, TUMRGBD, associate, read_file_list


def tum_associate_reference(first: dict, second: dict, offset: float, max_difference: float) -> list:
    """TUM's associate.py, as its text describes it: every close pair, closest first, each stamp once."""
    first_keys, second_keys = list(first), list(second)
    potential = sorted((abs(a - (b + offset)), a, b) for a in first_keys for b in second_keys
                       if abs(a - (b + offset)) < max_difference)
    matches = []
    for _, a, b in potential:
        if a in first_keys and b in second_keys:
            first_keys.remove(a)
            second_keys.remove(b)
            matches.append((a, b))
    return sorted(matches)


@pytest.mark.parametrize("seed", range(5))
def test_association_is_tums_rule(seed):
    rng = np.random.default_rng(seed)
    a = np.round(np.cumsum(rng.uniform(0.01, 0.05, 200)), 4)
    b = np.round(np.sort(rng.uniform(0, a[-1], 150)), 4)
    offset = float(rng.uniform(-0.01, 0.01))
    expected = tum_associate_reference(dict.fromkeys(a.tolist()), dict.fromkeys(b.tolist()), offset, 0.02)
    assert associate(a, b, offset=offset, max_difference=0.02) == expected
    assert len(expected) > 20


def test_sequence_reads_into_clips_with_the_known_motion_and_depth(tmp_path):
    seq = tmp_path / "rgbd_dataset_freiburg1_fixture"
    info = write_tum_sequence(seq, frames=12)
    # the fixture's frames are pinhole renders: read them as such (the next test undistorts)
    data = TUMRGBD(seq, frames=3, size=(24, 32), stride=2, undistort=False)
    assert len(data) == 12
    clip = data[5]
    assert clip.meta["undistorted"] is False
    assert clip.meta["frames"] == [5, 3, 7]
    # TUM's fr1 intrinsics are for 640 x 480 frames: scaled by 20 to the 32 x 24 model input
    fx, fy, cx, cy = TUM_INTRINSICS["fr1"]
    np.testing.assert_allclose(clip.intrinsics.numpy(), [fx / 20, fy / 20, (cx + 0.5) / 20 - 0.5,
                                                         (cy + 0.5) / 20 - 0.5], rtol=1e-6)
    assert clip.meta["intrinsics_source"] == "published fr1"
    # depth: value / 5000, the hole stays 0
    eval_depth = clip.meta["eval_depth"]
    assert eval_depth.shape == info["size"] and float(eval_depth[10, 10]) == pytest.approx(WALL)
    assert float(eval_depth[0, 0]) == 0.0 and clip.depth.shape == (24, 32)
    # poses: world-to-camera relative to the keyframe, camera moving along +x at SPEED
    t = np.array(clip.meta["timestamps"])
    for j in (1, 2):
        expected_x = -SPEED * (t[j] - t[0])  # g_j inv(g_0) translates by -(c_j - c_0)
        assert float(clip.poses[j, 0, 3]) == pytest.approx(expected_x, abs=SPEED * 0.006)
    assert torch.allclose(clip.poses[:, :3, :3], torch.eye(3).expand(3, 3, 3), atol=1e-6)


def test_freiburg1_frames_and_depth_are_undistorted_as_opencv_does(tmp_path):
    """The published fr1 calibration's distortion: the frames as cv2.remap undistorts them into the
    least-zoomed pinhole camera that sees the frame everywhere; the depth by nearest neighbour."""
    cv2 = pytest.importorskip("cv2", reason="the OpenCV reference needs opencv (pip install opencv-python-headless)")
    from deepv2cd.data.tum import TUM_DISTORTION
    from deepv2cd.geometry.distortion import inner_intrinsics

    seq = tmp_path / "rgbd_dataset_freiburg1_fixture"
    write_tum_sequence(seq, frames=4, size=(120, 160))
    clip = TUMRGBD(seq, frames=2, size=None)[0]
    assert clip.meta["undistorted"] is True
    K = np.array(TUM_INTRINSICS["fr1"]) / 4 + [0, 0, -0.375, -0.375]  # 640 x 480 -> 160 x 120
    dist = np.array(TUM_DISTORTION["fr1"])
    K_new = inner_intrinsics((120, 160), K, dist).numpy()
    assert 1.03 < K_new[0] / K[0] < 1.09 and np.allclose(K_new[2:], K[2:])
    np.testing.assert_allclose(clip.intrinsics.numpy(), K_new, rtol=1e-6)
    matrix = lambda k: np.array([[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1]])  # noqa: E731
    mx, my = cv2.initUndistortRectifyMap(matrix(K), dist, None, matrix(K_new), (160, 120), cv2.CV_32FC1)
    raw = np.array(Image.open(sorted((seq / "rgb").iterdir())[0])).astype(np.float32)
    ref = cv2.remap(raw, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    ours = clip.images[0].permute(1, 2, 0).numpy()
    # no empty pixel left, and the values OpenCV gives (to its 1/32-pixel interpolation weights;
    # the fixture's stripes wrap from 255 to 0, where a neighbour mixes the two)
    assert ours.min() >= 0 and np.median(np.abs(ours - ref)) < 0.2
    assert np.mean(np.abs(ours - ref) < 2) > 0.97
    # the depth: nearest neighbour, the hole in the corner moved with the frame
    depth = clip.meta["eval_depth"].numpy()
    assert np.all((depth == 0) | np.isclose(depth, WALL)) and depth[0, 0] == 0 and depth[60, 80] > 0
    assert TUMRGBD(seq, frames=2, size=None, undistort=False)[0].meta["undistorted"] is False
    with pytest.raises(ValueError, match="undistort"):
        TUMRGBD(seq, undistort="yes")


def test_an_intrinsics_file_of_nine_numbers_brings_its_distortion(tmp_path):
    seq = tmp_path / "seq"
    write_tum_sequence(seq, frames=3)
    (seq / "intrinsics.txt").write_text("60 60 31.5 23.5 0.1 0 0 0 0\n")
    clip = TUMRGBD(seq, frames=2, size=None)[0]
    assert clip.meta["undistorted"] is True and clip.intrinsics[0] > 60
    (seq / "intrinsics.txt").write_text("60 60 31.5 23.5 0.1 0\n")
    with pytest.raises(ValueError, match="k1 k2 p1 p2 k3"):
        TUMRGBD(seq, frames=2, size=None)


def test_intrinsics_file_and_explicit_values_win(tmp_path):
    seq = tmp_path / "rgbd_dataset_freiburg3_fixture"
    write_tum_sequence(seq, frames=4)
    assert TUMRGBD(seq, size=None)[0].meta["intrinsics_source"] == "published fr3"
    (seq / "intrinsics.txt").write_text("100 101 31.5 23.5\n")
    clip = TUMRGBD(seq, size=None)[0]
    np.testing.assert_allclose(clip.intrinsics.numpy(), [100, 101, 31.5, 23.5])
    assert TUMRGBD(seq, size=None, intrinsics=(50, 50, 32, 24))[0].intrinsics[0] == 50
    with pytest.raises(ValueError, match="fx, fy, cx, cy"):
        TUMRGBD(seq, intrinsics=(50, 50, 32))


def test_folder_of_sequences_and_list_files(tmp_path):
    write_tum_sequence(tmp_path / "a", frames=4)
    write_tum_sequence(tmp_path / "b", frames=6, seed=1)
    data = TUMRGBD(tmp_path, frames=2, keyframe_step=2)
    assert len(data) == 2 + 3 and {data[0].meta["sequence"], data[4].meta["sequence"]} == {"a", "b"}
    listing = read_file_list(tmp_path / "a" / "rgb.txt")
    assert len(listing) == 4 and all(v[0].startswith("rgb/") for v in listing.values())


def test_bad_sequences_fail_with_one_clear_error(tmp_path):
    seq = tmp_path / "seq"
    write_tum_sequence(seq, frames=4)
    with pytest.raises(FileNotFoundError, match="TUM RGB-D folder not found"):
        TUMRGBD(tmp_path / "nothing")
    (seq / "groundtruth.txt").rename(seq / "gt.bak")
    with pytest.raises(FileNotFoundError, match="groundtruth.txt: missing"):
        TUMRGBD(seq)
    (seq / "gt.bak").rename(seq / "groundtruth.txt")
    # depth stamps a second late: nothing can be associated
    late = tmp_path / "late"
    write_tum_sequence(late, frames=4, depth_delay=1.0)
    with pytest.raises(ValueError, match="no time stamp of rgb.txt has one of depth.txt within 0.02 s"):
        TUMRGBD(late)
    # an 8-bit depth PNG, and a depth map of another size
    first_depth = sorted((seq / "depth").glob("*.png"))[0]
    Image.fromarray(np.zeros((48, 64), np.uint8)).save(first_depth)
    with pytest.raises(ValueError, match="expected a 16-bit single-channel PNG"):
        TUMRGBD(seq)[0]
    Image.fromarray(np.zeros((24, 64), np.uint16)).save(first_depth)
    with pytest.raises(ValueError, match="depth map of size 64x24, the colour frames are 64x48"):
        TUMRGBD(seq)[0]
    (seq / "rgb.txt").write_text("# nothing\n")
    with pytest.raises(ValueError, match="lists no frames"):
        TUMRGBD(seq)


def test_eval_runs_on_a_tum_sequence(tmp_path, capsys):
    import json
    from pathlib import Path

    from deepv2cd.cli import main

    weights = Path(__file__).resolve().parents[2] / "weights" / "deepv2cd-driving"
    seq = tmp_path / "rgbd_dataset_freiburg2_fixture"
    write_tum_sequence(seq, frames=6)
    out = tmp_path / "eval"
    assert main(["eval", "--checkpoint", str(weights), "--data", "tum-rgbd", "--root", str(seq), "--limit", "2",
                 "--data-option", "stride=2", "--out", str(out), "--no-report", "--no-progress"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["protocol"]["max_depth"] == 10.0 and metrics["count"] == 2
    assert metrics["protocol"]["undistorted"] is True  # the published fr2 calibration has a distortion
    # every native pixel with depth is evaluated: the frame minus the 4 x 4 hole (as undistorted), twice
    data = TUMRGBD(seq, frames=3, size=(96, 128), stride=2)
    with_depth = sum(int((data[i].meta["eval_depth"] > 0).sum()) for i in range(2))
    assert metrics["calibration"]["pixels"] == with_depth and with_depth > 2 * (48 * 64 - 64)
    assert 0 < metrics["depth"]["abs_rel"] < 1
    assert metrics["poses"]["frames"] == 2 * 4
    trajectory = json.loads((out / "trajectory.json").read_text())["sequences"]["rgbd_dataset_freiburg2_fixture"]
    assert trajectory["frames"] == 3 and trajectory["ate_m"] >= 0 and trajectory["identity_rpe_deg"] < 1e-6
    assert main(["eval", "--checkpoint", str(weights), "--data", "tum-rgbd", "--root", str(seq),
                 "--data-option", "stride", "--out", str(tmp_path / "e2")]) == 2
    assert "--data-option: expected KEY=VALUE" in capsys.readouterr().err


def test_written_sequences_read_back_exactly(tmp_path):
    from deepv2cd.data import SynthDrive
    from deepv2cd.data.tum_writer import MAX_TUM_DEPTH, write_tum_sequence

    clip = SynthDrive(num_clips=1, frames=5, size=(48, 64), seed=7)[0]
    n = clip.images.shape[0]
    depth = clip.depth[None].repeat(n, 1, 1)
    seq = write_tum_sequence(tmp_path / "drive", clip.images, depth, clip.poses, clip.intrinsics)
    back = TUMRGBD(seq, frames=n, size=None, max_depth=20.0)  # above the 13.1 m the format holds
    assert len(back) == n
    first = back[n // 2]  # the middle keyframe's window holds every frame
    assert first.meta["intrinsics_source"].endswith("intrinsics.txt")
    np.testing.assert_allclose(first.intrinsics.numpy(), clip.intrinsics.numpy(), rtol=1e-6)
    order = first.meta["frames"]
    g = clip.poses.double().numpy()
    expected = np.stack([g[k] @ np.linalg.inv(g[order[0]]) for k in order])
    np.testing.assert_allclose(first.poses.numpy(), expected, atol=1e-5)
    assert torch.equal(first.images, clip.images[order].round())
    # depth: 1/5000 m steps, beyond 13.1 m (TUM's 16-bit range) stored as "no depth"
    z, z_back = clip.depth, first.meta["eval_depth"]
    near = (z > 0) & (z <= MAX_TUM_DEPTH)
    assert (z_back[near] - z[near]).abs().max() <= 0.5 / 5000 + 1e-6
    assert (z_back[~near] == 0).all() and near.any() and (~near).any()
    with pytest.raises(ValueError, match="depth: expected"):
        write_tum_sequence(tmp_path / "bad", clip.images, depth[:2], clip.poses, clip.intrinsics)
    assert not (tmp_path / "bad").exists()


def test_frames_are_resized_as_pillow_averages_them():
    # the reference: Pillow's bilinear resize, which averages when shrinking; plain bilinear sampling
    # of a fine checkerboard aliases it, the averaging resize gives its mean grey
    from PIL import Image

    from deepv2cd.data.raster import resize_antialiased, resize_bilinear

    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (120, 160, 3)).astype(np.uint8)
    ours = resize_antialiased(torch.from_numpy(frame).permute(2, 0, 1).float(), (24, 32))
    pil = np.asarray(Image.fromarray(frame).resize((32, 24), Image.BILINEAR), dtype=np.float32)
    assert np.abs(ours.permute(1, 2, 0).numpy() - pil).max() <= 1.5
    board = torch.from_numpy(((np.indices((120, 160)).sum(0) % 2) * 255).astype(np.float32))[None]
    assert resize_antialiased(board, (24, 32)).sub(127.5).abs().max() < 2.0
    assert resize_bilinear(board, (24, 32)).sub(127.5).abs().max() > 100.0


def test_eval_aligns_the_poses_of_large_tum_frames_at_twice_the_network_size(tmp_path):
    # as deepv2cd predict does on real video: with the pose refinement on, frames larger than the
    # network's input are read at up to refinement_scale (2) times its size, where the poses are
    # aligned; the networks see their own size and the depth is scored at the native size
    import json

    from deepv2cd.cli import main
    from deepv2cd.models import DeepV2cD, ModelConfig

    torch.manual_seed(0)
    weights = tmp_path / "tiny"
    config = ModelConfig.preset("cpu").replace(height=32, width=64, iterations=1, frames=3)
    DeepV2cD(config).save(weights)
    seq = tmp_path / "rgbd_dataset_freiburg2_fixture"
    write_tum_sequence(seq, frames=4, size=(96, 128))
    (seq / "intrinsics.txt").write_text("104 104 63.5 47.5\n")  # a pinhole camera: every pixel kept
    # five-point poses read the frames as large as they allow in the network's 2:1 aspect, where
    # they are matched
    for flag, source, size in (("--refine-poses", "network", [64, 128]), ("--no-refine-poses", "network", [32, 64]),
                               ("--no-refine-poses", "five-point", [64, 128])):
        out = tmp_path / f"{flag}{source}"
        assert main(["eval", "--checkpoint", str(weights), "--data", "tum-rgbd", "--root", str(seq), "--limit", "1",
                     "--out", str(out), "--no-report", "--no-progress", "--no-trajectory", flag,
                     "--pose-source", source]) == 0
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["protocol"]["size"] == size and metrics["calibration"]["pixels"] == 96 * 128 - 16
