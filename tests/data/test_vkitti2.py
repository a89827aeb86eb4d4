"""Virtual KITTI 2: `deepv2cd synth` round trip, the published layout, the 95/5 split, bad trees."""

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from deepv2cd.cli import main
from deepv2cd.data import VKITTI2, SynthDrive
from deepv2cd.data.registry import DataRequest, build_dataset
from deepv2cd.data.vkitti2 import cover, split_of, window
from deepv2cd.data.vkitti2_files import BBOX_HEADER, EXTRINSIC_HEADER, INTRINSIC_HEADER
from deepv2cd.geometry import crop_intrinsics, resize_intrinsics

SIZE = (48, 160)
SEED = 5


@pytest.fixture(scope="module")
def tree(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "vk"
    assert main(["synth", "--out", str(out), "--clips", "3", "--frames", "5", "--size", "48x160",
                 "--seed", str(SEED), "--preview"]) == 0
    return out


@pytest.fixture
def copy(tree, tmp_path) -> Path:
    dst = tmp_path / "vk"
    shutil.copytree(tree, dst)
    return dst


def test_synth_then_vkitti2_round_trip(tree):
    vk = VKITTI2(tree, split="all")
    sd = SynthDrive(3, frames=5, size=SIZE, seed=SEED)
    assert len(vk) == 3
    for i in range(3):
        a, b = sd[i], vk[i]
        assert b.meta["scene"] == f"Scene{i:02d}" and b.meta["frame_ids"] == a.meta["frame_ids"]
        assert (a.depth - b.depth).abs().max() <= 0.01
        assert torch.equal(a.depth > 0, b.depth > 0)  # sky stays "no ground truth"
        assert (a.poses - b.poses).abs().max() <= 1e-5
        assert torch.equal(a.intrinsics, b.intrinsics)
        assert torch.equal(a.dynamic, b.dynamic)
        assert (a.images - b.images).abs().mean() < 4.0  # JPEG, quality 95
    lid_vk = VKITTI2(tree, split="all", gt="lidar")
    lid_sd = SynthDrive(3, frames=5, size=SIZE, seed=SEED, gt="lidar")
    for i in range(3):
        a, b = lid_sd[i], lid_vk[i]
        assert torch.equal(a.depth > 0, b.depth > 0)
        assert (a.depth - b.depth).abs().max() <= 0.01
        assert (b.depth_dense - a.depth_dense).abs().max() <= 0.01


def test_written_tree_has_the_published_formats(tree):
    seq = tree / "Scene01" / "clone"
    lines = (seq / "extrinsic.txt").read_text().splitlines()
    assert lines[0] == EXTRINSIC_HEADER and len(lines) == 1 + 5 * 2
    assert [tuple(map(int, ln.split()[:2])) for ln in lines[1:3]] == [(0, 0), (0, 1)]
    assert all(len(ln.split()) == 18 and ln.split()[-4:] == ["0", "0", "0", "1"] for ln in lines[1:])
    assert (seq / "intrinsic.txt").read_text().splitlines()[0] == INTRINSIC_HEADER
    # Camera_1 sits 0.532725 m to the right: same rotation, x translation shifted.
    r0, r1 = (np.array(ln.split()[2:], float).reshape(4, 4) for ln in lines[1:3])
    np.testing.assert_allclose(r1[:3, :3], r0[:3, :3])
    np.testing.assert_allclose(r1[0, 3] - r0[0, 3], -0.532725, atol=1e-7)
    depth = np.asarray(Image.open(seq / "frames/depth/Camera_0/depth_00002.png"))
    assert depth.dtype == np.uint16 and depth.shape == SIZE and (depth == 65535).any()
    inst = Image.open(seq / "frames/instanceSegmentation/Camera_0/instancegt_00002.png")
    assert inst.mode == "P"
    assert Image.open(seq / "frames/rgb/Camera_0/rgb_00000.jpg").format == "JPEG"
    assert Image.open(tree / "preview.png").size[0] > 4 * SIZE[1]
    # bbox.txt: isMoving agrees with the moving mask of the keyframe.
    rows = (seq / "bbox.txt").read_text().splitlines()
    assert rows[0] == BBOX_HEADER
    table = [r.split() for r in rows[1:]]
    assert all(len(r) == 11 and r[10] in ("True", "False") for r in table)
    r = SynthDrive(3, frames=5, size=SIZE, seed=SEED).render(1)
    moving = {int(t[2]) for t in table if t[0] == "2" and t[1] == "0" and t[10] == "True"}
    inst_arr = np.asarray(inst).astype(int)
    assert np.array_equal((inst_arr > 0) & np.isin(inst_arr - 1, sorted(moving)), r.dynamic[2])
    for t in table:
        if t[0] == "2" and t[1] == "0":
            assert int(t[7]) == (inst_arr == int(t[2]) + 1).sum()


def test_resize_follows_intrinsics_and_keeps_depth_values(tree):
    full = VKITTI2(tree, split="all", gt="lidar")[0]
    half = VKITTI2(tree, split="all", gt="lidar", size=(24, 80))[0]
    assert half.images.shape == (5, 3, 24, 80)
    assert torch.allclose(half.intrinsics, resize_intrinsics(full.intrinsics, SIZE, (24, 80)))
    assert set(half.depth_dense.unique().tolist()) <= set(full.depth_dense.unique().tolist())
    assert 0 < (half.depth > 0).sum() <= (full.depth > 0).sum()
    assert set(half.depth[half.depth > 0].tolist()) <= set(full.depth[full.depth > 0].tolist())
    # A wider target: scale to cover it, cut the surplus rows from the top (no distortion).
    wide = VKITTI2(tree, split="all", gt="lidar", size=(16, 80))[0]
    assert wide.images.shape == (5, 3, 16, 80)
    assert torch.equal(wide.images, half.images[..., 8:, :])
    assert torch.allclose(wide.intrinsics, crop_intrinsics(half.intrinsics, 8, 0))
    assert torch.equal(wide.depth_dense, half.depth_dense[8:]) and torch.equal(wide.dynamic, half.dynamic[8:])
    assert cover((192, 1088), (375, 1242)) == ((329, 1088), 137, 0)


def _write_long_sequence(root: Path, n: int = 130, static: int = 20) -> None:
    """A tiny Virtual KITTI 2 tree as the archives extract side by side: the camera stands still
    for `static` frames, then drives 1 m per frame."""
    rel = Path("Scene02") / "clone"
    text = root / "vkitti_2.0.3_textgt" / rel
    rgb = root / "vkitti_2.0.3_rgb" / rel / "frames/rgb/Camera_0"
    depth = root / "vkitti_2.0.3_depth" / rel / "frames/depth/Camera_0"
    for d in (text, rgb, depth):
        d.mkdir(parents=True)
    intr, extr = [INTRINSIC_HEADER], [EXTRINSIC_HEADER]
    for f in range(n):
        y = max(0, f - static + 1) * 1.0
        g = np.array([[1, 0, 0, 0], [0, 0, -1, 1.65], [0, 1, 0, -y], [0, 0, 0, 1]], float)
        for cam in (0, 1):
            intr.append(f"{f} {cam} 725.0087 725.0087 620.5 187")
            gc = g.copy()
            gc[0, 3] -= 0.532725 * cam
            extr.append(f"{f} {cam} " + " ".join(f"{v:g}" for v in gc.reshape(-1)))
        Image.fromarray(np.full((6, 10, 3), f % 255, np.uint8)).save(rgb / f"rgb_{f:05d}.jpg")
        Image.fromarray(np.full((6, 10), 1000 + f, np.uint16)).save(depth / f"depth_{f:05d}.png")
    (text / "intrinsic.txt").write_text("\n".join(intr) + "\n")
    (text / "extrinsic.txt").write_text("\n".join(extr) + "\n")


def test_split_is_95_5_with_a_gap_and_static_windows_dropped(tmp_path):
    _write_long_sequence(tmp_path)
    keys = {s: {k for _, k in VKITTI2(tmp_path, split=s).windows} for s in ("all", "train", "test")}
    moving = set(range(18, 128))  # windows 2..17 only see the standing camera
    assert keys["test"] == set(range(50, 55))
    gap = set(range(46, 50)) | set(range(55, 59))
    assert keys["train"] == moving - keys["test"] - gap
    assert keys["all"] == moving
    assert {k for _, k in VKITTI2(tmp_path, filter_static=False).windows} == set(range(2, 128))
    clip = VKITTI2(tmp_path, split="test")[0]
    assert clip.meta["frame_ids"] == [50, 48, 49, 51, 52] == window(50, 5)
    assert clip.dynamic is None  # no instanceSegmentation / bbox.txt in this tree
    assert torch.allclose(clip.intrinsics, torch.tensor([725.0087, 725.0087, 620.5, 187.0]))
    assert torch.allclose(clip.depth, torch.full((6, 10), 10.50))
    assert clip.poses[1, 2, 3] == -29.0 and clip.poses[0, 2, 3] == -31.0
    with pytest.raises(FileNotFoundError, match="Camera_1"):
        VKITTI2(tmp_path, camera=1)  # this tree has no right-camera images
    assert split_of("Scene19", 2, 5, 5) == "test" and split_of("Scene18", 2, 5, 5) == "train"
    with pytest.raises(FileNotFoundError, match="lidar"):
        VKITTI2(tmp_path, gt="lidar")


def test_registry_builds_vkitti2(tree):
    ds = build_dataset(DataRequest("vkitti2", root=str(tree), split="train", frames=5, size=SIZE))
    assert len(ds) == 3 and ds[0].images.shape == (5, 3, *SIZE)


def test_missing_or_not_a_tree(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere"):
        VKITTI2(tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError, match="not a Virtual KITTI 2 tree"):
        VKITTI2(tmp_path)


def test_missing_extrinsic_names_the_file(copy):
    (copy / "Scene01/clone/extrinsic.txt").unlink()
    with pytest.raises(FileNotFoundError, match=r"Scene01/clone/extrinsic\.txt"):
        VKITTI2(copy)


def test_half_written_tree_names_the_missing_frame(copy):
    (copy / "Scene02/clone/frames/depth/Camera_0/depth_00003.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"depth_00003\.png"):
        VKITTI2(copy)
    shutil.rmtree(copy / "Scene00/clone/frames/depth")
    with pytest.raises(FileNotFoundError, match=r"Scene00/clone/frames/depth"):
        VKITTI2(copy)


def test_unreadable_image_names_the_file(copy):
    (copy / "Scene00/clone/frames/rgb/Camera_0/rgb_00001.jpg").write_bytes(b"not a jpeg")
    ds = VKITTI2(copy, scenes=["Scene00"])
    with pytest.raises(OSError, match=r"rgb_00001\.jpg: unreadable image"):
        ds[0]


def test_malformed_text_and_arguments(copy):
    path = copy / "Scene00/clone/intrinsic.txt"
    path.write_text("frame camera fx fy cx cy\n0 0 1 1 1 1\n")
    with pytest.raises(ValueError, match=r"intrinsic\.txt: expected the header"):
        VKITTI2(copy)
    with pytest.raises(ValueError, match="scenes"):
        VKITTI2(copy, scenes=["Scene07"])
    with pytest.raises(ValueError, match="split"):
        VKITTI2(copy, split="val")


def test_synth_stereo_writes_camera_1(tmp_path):
    out = tmp_path / "st"
    assert main(["synth", "--out", str(out), "--clips", "1", "--frames", "3", "--size", "24x64", "--stereo",
                 "--seed", "2"]) == 0
    left, right = VKITTI2(out, frames=3)[0], VKITTI2(out, frames=3, camera=1)[0]
    baseline = left.poses[:, 0, 3] - right.poses[:, 0, 3]
    torch.testing.assert_close(baseline, torch.full((3,), 0.532725), atol=1e-5, rtol=0)
    assert not torch.equal(left.images, right.images)
    assert right.dynamic is not None and (right.depth > 0).any()


def test_synth_command_bad_input(tree, tmp_path, capsys):
    assert main(["synth", "--out", str(tree), "--clips", "1", "--size", "32x96"]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["synth", "--out", str(tmp_path / "x"), "--clips", "1", "--size", "96"]) == 2
    assert "--size" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
