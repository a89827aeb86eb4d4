"""Writers and readers: depth PNG/npy, PLY point clouds, KITTI and TUM poses, the HTML page."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch
from kornia.geometry.conversions import rotation_matrix_to_quaternion
from PIL import Image

from deepv2cd.geometry import se3_exp
from deepv2cd.io import (
    Section,
    keep_mask,
    point_cloud,
    quaternion_to_rotation,
    read_depth_png,
    read_ply,
    read_poses_kitti,
    read_poses_tum,
    rotation_to_quaternion,
    save_depth_png,
    save_npy,
    save_ply,
    save_poses_kitti,
    save_poses_tum,
    write_index,
)


def _random_poses(n: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    xi = torch.randn(n, 6, generator=g, dtype=torch.float64) * torch.tensor([2.0, 0.5, 3.0, 0.3, 1.0, 0.2],
                                                                            dtype=torch.float64)
    return se3_exp(xi)


def test_depth_png_is_uint16_millimetres(tmp_path):
    depth = np.array([[1.2344, 0.0, 70.0], [np.nan, -1.0, 0.0002]], dtype=np.float32)
    save_depth_png(tmp_path / "d.png", depth)
    raw = np.asarray(Image.open(tmp_path / "d.png"))
    assert raw.dtype == np.uint16
    # 70 m saturates; 0.2 mm is still a depth, so it is written as 1 mm, not as "none"
    assert raw.tolist() == [[1234, 0, 65535], [0, 0, 1]]
    rng = np.random.default_rng(0)
    d = rng.uniform(0.5, 60.0, (16, 20)).astype(np.float32)
    save_depth_png(tmp_path / "r.png", d)
    assert np.abs(read_depth_png(tmp_path / "r.png") - d).max() <= 0.5e-3 + 1e-6
    save_npy(tmp_path / "d.npy", torch.from_numpy(d))
    assert np.array_equal(np.load(tmp_path / "d.npy"), d)


def test_kitti_file_is_camera_to_world_row_major_and_reads_back(tmp_path):
    poses = _random_poses(6)
    save_poses_kitti(tmp_path / "p.txt", poses)
    rows = np.loadtxt(tmp_path / "p.txt")
    assert rows.shape == (6, 12)
    c2w = torch.linalg.inv(poses)  # independent inverse
    assert np.allclose(rows, c2w[:, :3, :].reshape(6, 12).numpy(), atol=1e-8)
    assert torch.allclose(read_poses_kitti(tmp_path / "p.txt"), poses, atol=1e-8)
    (tmp_path / "bad.txt").write_text("1 2 3\n")
    with pytest.raises(ValueError, match=r"bad\.txt:1: expected 12 numbers"):
        read_poses_kitti(tmp_path / "bad.txt")


def test_tum_quaternions_match_kornia_and_read_back(tmp_path):
    poses = _random_poses(8, seed=1)
    # add rotations of exactly 180 degrees about each axis, where naive formulas lose precision
    for k, axis in enumerate(torch.eye(3, dtype=torch.float64)):
        poses[k, :3, :3] = 2 * torch.outer(axis, axis) - torch.eye(3, dtype=torch.float64)
    R = torch.linalg.inv(poses)[:, :3, :3]
    ours = rotation_to_quaternion(R.numpy())
    ref = rotation_matrix_to_quaternion(R)  # kornia: (w, x, y, z)
    ref = torch.cat([ref[:, 1:], ref[:, :1]], 1).numpy()
    sign = np.sign((ours * ref).sum(1, keepdims=True))
    assert np.allclose(ours, ref * sign, atol=1e-6)
    assert np.allclose(quaternion_to_rotation(ours), R.numpy(), atol=1e-9)
    stamps = np.arange(8) * 0.1
    save_poses_tum(tmp_path / "t.txt", poses, stamps)
    lines = [ln.split() for ln in (tmp_path / "t.txt").read_text().splitlines() if not ln.startswith("#")]
    assert all(len(ln) == 8 for ln in lines)
    centres = torch.linalg.inv(poses)[:, :3, 3].numpy()
    assert np.allclose(np.array([[float(v) for v in ln[1:4]] for ln in lines]), centres, atol=1e-8)
    t, back = read_poses_tum(tmp_path / "t.txt")
    assert np.allclose(t, stamps) and torch.allclose(back, poses, atol=1e-8)


def test_keep_mask_keeps_the_most_certain_share():
    valid = np.ones((4, 5), bool)
    valid[0, 0] = False
    unc = np.arange(20, dtype=float).reshape(4, 5)[::-1].copy()  # the last pixels are the most certain
    m = keep_mask(valid, unc, keep=25)
    assert m.sum() == round(0.25 * 19)
    assert m.ravel()[-5:].all() and not m.ravel()[:-5].any()
    assert keep_mask(valid, unc, keep=100).sum() == 19
    with pytest.raises(ValueError, match="keep"):
        keep_mask(valid, unc, keep=120)


def _parse_binary_ply(path):
    # An independent reader: header lines, then packed little-endian records.
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode().splitlines()
    count = int(next(ln for ln in header if ln.startswith("element vertex")).split()[2])
    assert "format binary_little_endian 1.0" in header
    dt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")])
    assert len(data) - end == count * dt.itemsize
    return np.frombuffer(data[end:], dtype=dt)


@pytest.mark.parametrize("binary", [True, False])
def test_point_cloud_vertices_are_back_projected_kept_pixels(tmp_path, binary):
    H, W = 6, 8
    rng = np.random.default_rng(2)
    depth = rng.uniform(1.0, 20.0, (H, W)).astype(np.float32)
    depth[0, :3] = 0.0  # no depth: never a vertex
    image = rng.integers(0, 256, (3, H, W)).astype(np.float32)
    sigma = rng.uniform(0.1, 2.0, (H, W)).astype(np.float32)
    K = np.array([7.0, 6.5, 3.6, 2.4])
    points, colors, mask = point_cloud(depth, image, K, uncertainty=sigma, keep=60)
    save_ply(tmp_path / "c.ply", points, colors, binary=binary)

    valid = depth > 0
    n_keep = round(0.6 * valid.sum())
    threshold = np.sort(sigma[valid])[n_keep - 1]
    expected_mask = valid & (sigma <= threshold)
    assert mask.sum() == n_keep and np.array_equal(mask, expected_mask)
    v, u = np.nonzero(expected_mask)  # row-major order
    Z = depth[v, u]
    expected = np.stack([(u - K[2]) / K[0] * Z, (v - K[3]) / K[1] * Z, Z], 1)
    ply = read_ply(tmp_path / "c.ply")
    got = np.stack([ply["x"], ply["y"], ply["z"]], 1)
    assert got.shape == (n_keep, 3) and np.allclose(got, expected, rtol=1e-5, atol=1e-5)
    assert np.array_equal(np.stack([ply["red"], ply["green"], ply["blue"]], 1), image[:, v, u].T.astype(np.uint8))
    if binary:
        raw = _parse_binary_ply(tmp_path / "c.ply")
        assert np.allclose(np.stack([raw["x"], raw["y"], raw["z"]], 1), expected, rtol=1e-5, atol=1e-5)
    else:
        text = (tmp_path / "c.ply").read_text().splitlines()
        assert text[1] == "format ascii 1.0" and len(text) == text.index("end_header") + 1 + n_keep


def test_page_is_self_contained_and_links_every_output(tmp_path):
    from deepv2cd import viz

    kf = tmp_path / "kf_000002"
    kf.mkdir()
    for name in ("image.png", "depth_color.png", "sigma_color.png", "entropy_color.png"):
        viz.save_rgb_png(kf / name, np.zeros((4, 6, 3), np.uint8))
    viz.save_rgb_png(tmp_path / "trajectory.png", np.zeros((4, 4, 3), np.uint8))
    viz.save_rgb_png(tmp_path / "extra.png", np.zeros((4, 4, 3), np.uint8))
    files = {k: f"kf_000002/{k.replace('_color', '_color.png').replace('image', 'image.png')}"
             for k in ("image", "depth_color", "sigma_color", "entropy_color")}
    files.update(depth_png="kf_000002/depth.png", depth_npy="kf_000002/depth.npy", ply="kf_000002/points.ply",
                 poses_kitti="kf_000002/poses_kitti.txt", poses_tum="kf_000002/poses_tum.txt")
    summary = {
        "title": "t <b>", "warnings": ["untrained <model>"], "input": {"source": "x"},
        "keyframes": [{"frame": 2, "name": "c.png", "dir": "kf_000002", "window_names": ["a", "b", "c.png"],
                       "files": files, "motion": [{"frame": 1, "distance": 1.0, "axial": 0.9, "rotation_deg": 1.0}],
                       "stats": {"depth_min": 1.0, "depth_median": 2.0, "depth_max": 3.0, "sigma_mean": 0.5,
                                 "entropy_mean": 1.0, "points": 10, "keep_percent": 100}}],
        "trajectory": {"kitti": "trajectory_kitti.txt", "tum": "trajectory_tum.txt", "plot": "trajectory.png"},
    }
    page = write_index(tmp_path, summary, sections=[Section("extra", "<p>x</p>", [("extra.png", "e")])])
    text = page.read_text()
    assert "untrained &lt;model&gt;" in text and "t &lt;b&gt;" in text
    assert not re.search(r"(src|href)=\"(https?:)?//", text)
    assert text.count("data:image/png;base64,") == 6
    for rel in files.values():
        assert f'href="{rel}"' in text
    linked = write_index(tmp_path, summary, embed_limit=0).read_text()
    assert "data:image" not in linked and 'src="kf_000002/depth_color.png"' in linked
