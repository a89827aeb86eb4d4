"""Poses from lidar: scan registration against known motions, the camera conversion in closed form,
the consistency figures against evo, the KITTI raw drive without OXTS, and the real drive."""

from __future__ import annotations

import importlib.util
import json
import shutil

import numpy as np
import pytest
import torch
from fixtures.kitti_raw import TEST_DRIVE, write_kitti_raw

from deepv2cd.cli import main
from deepv2cd.data.kitti import KITTIRaw
from deepv2cd.data.kitti_calib import load_kitti_calibration
from deepv2cd.data.kitti_lidar_poses import lidar_pose_file
from deepv2cd.data.lidar_odometry import (
    RegistrationConfig,
    camera_poses_from_lidar,
    consistency_report,
    evo_trajectory_errors,
    lidar_odometry,
    prepare_scan,
    register_pair,
    registrations,
)
from deepv2cd.io.poses import rigid_inverse, save_poses_kitti

pytest.importorskip("small_gicp", reason="lidar registration needs small-gicp (pip install 'deepv2cd[lidar]')")
needs_gtsam = pytest.mark.skipif(importlib.util.find_spec("gtsam") is None,
                                 reason="the pose graph of the longer hops needs gtsam (pip install 'deepv2cd[lidar]')")


def _se3(yaw_deg: float = 0.0, t=(0.0, 0.0, 0.0), pitch_deg: float = 0.0) -> np.ndarray:
    a, b = np.radians(yaw_deg), np.radians(pitch_deg)
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    Ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    T = np.eye(4)
    T[:3, :3] = Rz @ Ry
    T[:3, 3] = t
    return T


def street(rng: np.random.Generator, n: int = 30000) -> np.ndarray:
    """Static street points (velodyne frame of the first scan): road, two facades, a back wall, poles."""
    parts = [
        np.c_[rng.uniform(-20, 50, n), rng.uniform(-9, 9, n), np.full(n, -1.73)],             # road
        np.c_[rng.uniform(-20, 50, n // 2), np.full(n // 2, 9.0), rng.uniform(-1.7, 6, n // 2)],   # facades
        np.c_[rng.uniform(-20, 50, n // 2), np.full(n // 2, -9.0), rng.uniform(-1.7, 6, n // 2)],
        np.c_[np.full(n // 4, 50.0), rng.uniform(-9, 9, n // 4), rng.uniform(-1.7, 6, n // 4)],   # back wall
    ]
    for x, y in ((8, 5), (15, -6), (22, 4), (30, -3), (36, 6), (12, -2.5)):
        angle = rng.uniform(0, 2 * np.pi, 800)
        parts.append(np.c_[x + 0.3 * np.cos(angle), y + 0.3 * np.sin(angle), rng.uniform(-1.7, 3, 800)])
    return np.concatenate(parts)


def box(rng: np.random.Generator, centre, size, n: int = 12000) -> np.ndarray:
    """Points on the faces of an axis-aligned box (a vehicle)."""
    c, s = np.asarray(centre, float), np.asarray(size, float)
    p = rng.uniform(-0.5, 0.5, (n, 3))
    face = rng.integers(0, 3, n)
    p[np.arange(n), face] = np.sign(rng.uniform(-1, 1, n)) * 0.5
    return c + p * s


def in_frame(points_world: np.ndarray, T_w_velo: np.ndarray) -> np.ndarray:
    """The points as the sensor at ``T_w_velo`` sees them, with 1 cm range noise."""
    inv = rigid_inverse(T_w_velo)
    return points_world @ inv[:3, :3].T + inv[:3, 3]


def motion_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    D = rigid_inverse(T_true) @ T_est
    angle = np.degrees(np.arccos(np.clip((np.trace(D[:3, :3]) - 1) / 2, -1, 1)))
    return float(np.linalg.norm(D[:3, 3])), float(angle)


def test_a_known_motion_is_recovered_by_the_registration():
    rng = np.random.default_rng(0)
    world = street(rng)
    motion = _se3(yaw_deg=2.0, t=(1.2, 0.1, 0.02), pitch_deg=0.3)  # velodyne 1 -> velodyne 0
    scan0 = in_frame(world, np.eye(4)) + rng.normal(0, 0.01, world.shape)
    scan1 = in_frame(world, motion) + rng.normal(0, 0.01, world.shape)
    T, inliers = register_pair(scan0, scan1, init=np.eye(4))
    t_err, r_err = motion_error(T, motion)
    assert t_err < 0.02 and r_err < 0.05, (t_err, r_err)
    assert inliers > 0.6  # trimming at 1.5 x the median distance drops the tail of a static scene too


def test_trimming_keeps_a_large_moving_vehicle_from_pulling_the_motion():
    rng = np.random.default_rng(1)
    world = street(rng, n=12000)
    ego = _se3(t=(0.3, 0.0, 0.0))
    # a truck beside the car that moves 0.8 m forward between the scans while the car moves 0.3 m
    truck0 = box(rng, (4.0, -3.0, 0.0), (12.0, 2.5, 3.5), n=25000)
    truck1 = truck0 + np.array([0.8, 0.0, 0.0])
    scan0 = np.concatenate([in_frame(world, np.eye(4)), in_frame(truck0, np.eye(4))])
    scan1 = np.concatenate([in_frame(world, ego), in_frame(truck1, ego)])
    plain, _ = register_pair(scan0, scan1, config=RegistrationConfig(trim=0.0))
    trimmed, _ = register_pair(scan0, scan1)
    plain_err, _ = motion_error(plain, ego)
    trimmed_err, _ = motion_error(trimmed, ego)
    assert trimmed_err < 0.05, trimmed_err
    assert trimmed_err < 0.5 * plain_err, (trimmed_err, plain_err)


@pytest.mark.parametrize("hops", [1, pytest.param(3, marks=needs_gtsam)])
def test_the_odometry_follows_a_curving_drive(hops):
    rng = np.random.default_rng(2)
    world = street(rng, n=15000)
    step = _se3(yaw_deg=1.0, t=(1.0, 0.0, 0.0))
    truth = [np.eye(4)]
    for _ in range(4):
        truth.append(truth[-1] @ step)
    scans = [in_frame(world, T) + rng.normal(0, 0.01, world.shape) for T in truth]
    poses, inliers = lidar_odometry(scans, RegistrationConfig(hops=hops))
    assert poses.shape == (5, 4, 4) and inliers.shape == (4,)
    for est, T in zip(poses, truth):
        t_err, r_err = motion_error(est, T)
        assert t_err < 0.05 and r_err < 0.1


@needs_gtsam
def test_each_scan_is_prepared_once_a_pass_and_every_pair_reports_progress(monkeypatch):
    import deepv2cd.data.lidar_odometry as odometry

    rng = np.random.default_rng(5)
    world = street(rng, n=8000)
    truth = [_se3(yaw_deg=0.5 * k, t=(0.6 * k, 0.0, 0.0)) for k in range(6)]
    scans = [in_frame(world, T) + rng.normal(0, 0.01, world.shape) for T in truth]
    raw = register_pair(scans[0], scans[2])
    prepared = register_pair(prepare_scan(scans[0]), prepare_scan(scans[2]))
    np.testing.assert_array_equal(raw[0], prepared[0])
    assert raw[1] == prepared[1]
    prepares, calls = [], []

    def counted(points, config=None):
        prepares.append(len(points))
        return prepare_scan(points, config)

    monkeypatch.setattr(odometry, "prepare_scan", counted)
    poses, _ = lidar_odometry(scans, RegistrationConfig(hops=3), progress=lambda *pair: calls.append(pair))
    assert len(prepares) == 2 * len(scans)  # once for the chain, once for the longer hops
    # 5 consecutive pairs, then 0-2, 0-3, 1-3, 1-4, 2-4, 2-5, 3-5
    assert registrations(6, 3) == 12 and registrations(6, 1) == 5
    assert calls == [(k, 12) for k in range(1, 13)]
    for est, T in zip(poses, truth):
        t_err, r_err = motion_error(est, T)
        assert t_err < 0.03 and r_err < 0.1
    with pytest.raises(ValueError, match="too few points between 3.0 and 80.0 m"):
        prepare_scan(scans[0][:50])
    with pytest.raises(ValueError, match="scan frame 9: a scan has too few points"):
        lidar_odometry([scans[0], scans[1][:50]], names=["frame 8", "frame 9"])


def test_without_gtsam_the_longer_hops_fail_before_any_registration(monkeypatch, drive_without_oxts, capsys):
    import deepv2cd.data.lidar_odometry as odometry
    import deepv2cd.data.pose_graph as pose_graph

    def missing():
        raise ImportError("the pose graph needs gtsam: pip install 'deepv2cd[lidar]'")

    def never(*args, **kwargs):
        raise AssertionError("registered before finding gtsam missing")

    monkeypatch.setattr(pose_graph, "need_gtsam", missing)
    monkeypatch.setattr(odometry, "prepare_scan", lambda points, config=None: points)
    monkeypatch.setattr(odometry, "register_pair", never)
    _, drive = drive_without_oxts
    scans = [np.zeros((200, 3))] * 3
    with pytest.raises(ImportError, match="needs gtsam"):
        lidar_odometry(scans)
    with pytest.raises(AssertionError, match="registered before"):
        lidar_odometry(scans, RegistrationConfig(hops=1))  # the chain alone needs no gtsam
    assert main(["lidar-poses", "--root", str(drive), "--no-check"]) == 2
    assert "error: the pose graph needs gtsam: pip install" in capsys.readouterr().err


def test_camera_poses_are_the_velodyne_motion_seen_from_the_camera():
    rng = np.random.default_rng(3)
    T_cam_velo = _se3(yaw_deg=-90, t=(0.0, -0.08, -0.27)) @ _se3(pitch_deg=90)
    T_w_velo = np.stack([np.eye(4), _se3(yaw_deg=3.0, t=(1.5, 0.2, 0.0))])
    g = camera_poses_from_lidar(T_w_velo, T_cam_velo)
    np.testing.assert_allclose(g[0], np.eye(4), atol=1e-12)
    # a world point (velodyne 0 frame) seen from camera 1 two ways: through velodyne 1, and through g_1
    p_velo0 = rng.normal(0, 5, 3)
    p_cam0 = T_cam_velo[:3, :3] @ p_velo0 + T_cam_velo[:3, 3]
    inv1 = rigid_inverse(T_w_velo[1])
    p_velo1 = inv1[:3, :3] @ p_velo0 + inv1[:3, 3]
    expected = T_cam_velo[:3, :3] @ p_velo1 + T_cam_velo[:3, 3]
    np.testing.assert_allclose(g[1][:3, :3] @ p_cam0 + g[1][:3, 3], expected, atol=1e-9)


def test_consistency_figures_match_evo_and_a_closed_form():
    pytest.importorskip("evo", reason="the ATE/RPE figures come from evo (pip install 'deepv2cd[lidar]')")
    line = np.stack([rigid_inverse(_se3(t=(0.0, 0.0, 0.5 * k))) for k in range(6)])
    assert evo_trajectory_errors(line, line)["ate_alignment"] == "origin"  # no unique SE(3) fit on a line
    truth = np.stack([rigid_inverse(_se3(yaw_deg=5 * k, t=(0.1 * k**2, 0.0, 0.5 * k))) for k in range(6)])
    assert consistency_report(truth, truth)["pair_translation_m"]["max"] < 1e-12
    # the same trajectory in another world frame: ATE is 0 after SE(3) alignment, RPE is 0
    moved = truth @ rigid_inverse(_se3(yaw_deg=20, t=(3.0, 1.0, 0.0)))
    errors = evo_trajectory_errors(truth, moved)
    assert errors["ate_m"] < 1e-6 and errors["rpe_m"] < 1e-6 and errors["rpe_deg"] < 1e-6
    # one camera displaced by d: the two steps around it are off by d each, the per-pair report says so
    bent = truth.copy()
    bent[3] = rigid_inverse(rigid_inverse(bent[3]) @ _se3(t=(0.1, 0.0, 0.0)))
    report = consistency_report(truth, bent)
    assert report["pair_translation_m"]["max"] == pytest.approx(0.1, abs=1e-9)
    rpe = evo_trajectory_errors(truth, bent)["rpe_m"]
    assert rpe == pytest.approx(np.sqrt(2 * 0.1**2 / 5), rel=1e-6)


@pytest.fixture()
def drive_without_oxts(tmp_path):
    tree = write_kitti_raw(tmp_path / "kitti")
    drive = tree.drive_dir(TEST_DRIVE)
    shutil.rmtree(drive / "oxts")
    return tree, drive


def _split(tmp_path, frames, name="split.txt"):
    path = tmp_path / name
    path.write_text("".join(f"2011_09_26/{TEST_DRIVE}_sync {k:010d} l\n" for k in frames))
    return path


def test_kitti_raw_reads_the_lidar_pose_file_of_a_drive_without_oxts(drive_without_oxts, tmp_path):
    tree, drive = drive_without_oxts
    n = len(list((drive / "image_02" / "data").glob("*.png")))
    g = np.stack([rigid_inverse(_se3(yaw_deg=0.5 * k, t=(0.1 * k, 0.0, 1.0 * k))) for k in range(n)])
    split = _split(tmp_path, [4, 5, 6])
    with pytest.raises(ValueError, match="no poses: neither oxts/data nor poses_lidar_image_02.txt.*lidar-poses"):
        KITTIRaw(tree.root, split_file=split)
    poses_root = tmp_path / "poses"
    save_poses_kitti(lidar_pose_file(poses_root / "2011_09_26" / f"{TEST_DRIVE}_sync"), torch.from_numpy(g))
    data = KITTIRaw(tree.root, split_file=split, poses_root=poses_root, size=(64, 192))
    clip = data[1]
    assert clip.meta["frames"] == [5, 3, 4, 6, 7]
    expected = np.stack([g[k] @ np.linalg.inv(g[5]) for k in clip.meta["frames"]])
    np.testing.assert_allclose(clip.poses.numpy(), expected, atol=1e-5)
    # windows clamped to the split's own run of frames
    clamped = KITTIRaw(tree.root, split_file=split, poses_root=poses_root, size=(64, 192), clamp_to_split=True)
    assert clamped[0].meta["frames"] == [4, 4, 4, 5, 6] and clamped[2].meta["frames"] == [6, 4, 5, 6, 6]
    # a pose file with the wrong number of lines
    save_poses_kitti(lidar_pose_file(poses_root / "2011_09_26" / f"{TEST_DRIVE}_sync"), torch.from_numpy(g[:-2]))
    with pytest.raises(ValueError, match=rf"{n - 2} poses, but the drive has frames 0 to {n - 1}"):
        KITTIRaw(tree.root, split_file=split, poses_root=poses_root)
    with pytest.raises(ValueError, match="poses='oxts'"):
        KITTIRaw(tree.root, split_file=split, poses="oxts")


@needs_gtsam
def test_lidar_poses_command_writes_the_file_and_refuses_bad_scans(drive_without_oxts, tmp_path, capsys):
    tree, drive = drive_without_oxts
    # replace the fixture's random scans by a street seen while driving 1 m per frame
    rng = np.random.default_rng(4)
    world = street(rng, n=8000)
    scans = sorted((drive / "velodyne_points" / "data").glob("*.bin"))
    for k, path in enumerate(scans):
        points = in_frame(world, _se3(t=(1.0 * k, 0.0, 0.0)))
        np.c_[points, np.ones(len(points))].astype(np.float32).tofile(path)
    out = tmp_path / "poses"
    assert main(["lidar-poses", "--root", str(tree.root), "--out", str(out), "--no-check"]) == 0
    pose_file = lidar_pose_file(out / "2011_09_26" / f"{TEST_DRIVE}_sync")
    lines = pose_file.read_text().splitlines()
    assert len(lines) == len(scans)
    # camera-to-world in KITTI odometry format: the camera centre moves along the velodyne's x axis
    # as the calibration turns it into camera 0's frame (nearly +z), 1 m per frame
    last = np.array(lines[-1].split(), dtype=float).reshape(3, 4)
    R_cam_velo = load_kitti_calibration(tree.root / "2011_09_26", 2).T_cam_velo[:3, :3]
    np.testing.assert_allclose(last[:, 3], R_cam_velo @ [len(scans) - 1.0, 0.0, 0.0], atol=0.03)
    report = json.loads(pose_file.with_suffix(".json").read_text())
    assert report["forward_backward"]["pair_translation_m"]["max"] < 0.05
    data = KITTIRaw(tree.root, split_file=_split(tmp_path, [2]), poses_root=out, size=(64, 192))
    assert data[0].poses[1:, 2, 3].abs().min() > 0.8  # neighbours 1 m or more along the optical axis
    # a scan whose size is not a multiple of 16 bytes, and a missing scan
    scans[3].write_bytes(b"\0" * 20)
    assert main(["lidar-poses", "--root", str(drive), "--out", str(out), "--no-check"]) == 2
    assert "4 float32 per point" in capsys.readouterr().err
    scans[3].unlink()
    assert main(["lidar-poses", "--root", str(drive), "--out", str(out), "--no-check"]) == 2
    assert "must be frames 0, 1, 2" in capsys.readouterr().err
    assert main(["lidar-poses", "--root", str(tmp_path / "nowhere")]) == 2
    assert "drive folder not found" in capsys.readouterr().err
    assert main(["lidar-poses", "--root", str(drive), "--hops", "0"]) == 2
    assert "--hops: expected a whole number >= 1" in capsys.readouterr().err


@needs_gtsam
def test_lidar_poses_of_the_real_drive_are_consistent_and_beat_identity(shared_data, tmp_path):
    root = shared_data / "real_kitti_traffic"
    if not root.is_dir():
        pytest.skip(f"{root} is absent")
    from deepv2cd.data.kitti_lidar_poses import write_lidar_poses

    drive = root / "2011_09_26" / "2011_09_26_drive_traffic_sync"
    report = write_lidar_poses(drive, out_dir=tmp_path, verbose=False)
    fb = report["forward_backward"]
    assert fb["pair_translation_m"]["mean"] < 0.01 and fb["pair_rotation_deg"]["mean"] < 0.05
    # against the images' own five-point poses, consecutive frames: 0.012 degrees and 0.86 of direction
    # (the chain of consecutive registrations alone: 0.028 and 1.86)
    check = report["five_point_check"]["1_frames"]
    assert check["pairs"] >= 40, check
    assert check["rotation_deg"]["mean"] < 0.02 and check["direction_deg"]["mean"] < 1.2, check
    moving = [r for r in report["warp_check"]["per_pair"] if r["pair"][0] < 48]  # the car still rolls
    assert np.mean([r["ratio"] for r in moving]) < 0.9
    assert all(r["ratio"] < 1.0 for r in moving)
    from deepv2cd.data.kitti_lidar_poses import lidar_pose_file

    five_point_poses_agree_with_the_lidar(drive, lidar_pose_file(tmp_path))


def five_point_poses_agree_with_the_lidar(drive, poses_file):
    """The classical poses `predict` starts from, on real creeping traffic, against these lidar poses:
    every keyframe-to-neighbour rotation within 0.06 degrees and every direction within 2, and on
    average 0.025 degrees and 1 degree (here 0.016 and 0.60; against the chain of consecutive
    registrations alone 0.043 and 1.53, at worst 0.081 and 4.2)."""
    from deepv2cd.data.kitti_calib import load_kitti_calibration
    from deepv2cd.data.raster import read_rgb
    from deepv2cd.eval.classical import direction_deg, five_point_pose, rotation_deg
    from deepv2cd.io.poses import read_poses_kitti

    K = load_kitti_calibration(drive.parent, 2, imu=False).intrinsics.tolist()
    w2c = read_poses_kitti(poses_file).double().numpy()
    frames = drive / "image_02" / "data"
    errors = []
    for k in (5, 14, 23, 32):
        key = read_rgb(frames / f"{k:010d}.png")
        for j in (k - 2, k - 1, k + 1, k + 2):
            ref = five_point_pose(key, read_rgb(frames / f"{j:010d}.png"), K)
            truth = w2c[j] @ np.linalg.inv(w2c[k])
            errors.append((rotation_deg(truth, ref.pose), direction_deg(ref.pose, truth)))
    errors = np.array(errors)
    assert errors[:, 0].max() < 0.06 and errors[:, 1].max() < 2.0, errors
    assert errors[:, 0].mean() < 0.025 and errors[:, 1].mean() < 1.0, errors
