"""Cityscapes loader on a fixture tree in the published layout (tests/fixtures/cityscapes.py)."""

import numpy as np
import pytest
import torch
from fixtures.cityscapes import BASELINE, FX, FY, SIZE, U0, V0, disparity_png, frame_image, write_cityscapes

from deepv2cd.data.cityscapes import Cityscapes, read_camera_json
from deepv2cd.data.registry import DataRequest, build_dataset
from deepv2cd.data.splits import CityscapesFrame, parse_cityscapes_split

H0, W0 = SIZE


@pytest.fixture(scope="module")
def fixture(tmp_path_factory):
    return write_cityscapes(tmp_path_factory.mktemp("cityscapes"))


@pytest.fixture(scope="module")
def data(fixture):
    return Cityscapes(fixture.root)


def test_published_split_file_parses_to_1525_frames(shared_data):
    frames = parse_cityscapes_split(shared_data / "splits" / "cityscapes_test_files.txt")
    assert len(frames) == 1525 and len(set(frames)) == 1525
    assert frames[0] == CityscapesFrame("leverkusen", "leverkusen_000039_000019")
    assert {f.city for f in frames} == {"berlin", "bielefeld", "bonn", "leverkusen", "mainz", "munich"}
    assert frames[0].offset(-2) == "leverkusen_000039_000017"


def test_bad_split_line(tmp_path):
    f = tmp_path / "test_files.txt"
    f.write_text("berlin berlin_000000_000019\nberlin bonn_000000_000019\n")
    with pytest.raises(ValueError, match=r"test_files\.txt:2"):
        parse_cityscapes_split(f)


def test_crops_the_bottom_quarter_and_resizes_as_manydepth(data):
    clip = data[0]
    assert clip.images.shape == (5, 3, 192, 512)
    # Manydepth keeps rows [0, 768) of the 1024-row image, then resizes 2048 x 768 -> 512 x 192.
    crop = frame_image(19)[: H0 * 3 // 4].astype(np.float64)
    rows, cols = np.meshgrid(np.arange(192), np.arange(512), indexing="ij")
    y = (rows + 0.5) * 768 / 192 - 0.5
    x = (cols + 0.5) * 2048 / 512 - 0.5
    # bilinear at these positions: the 4 source pixels are equally weighted (scale 4, offset 1.5)
    y0, x0 = np.floor(y).astype(int), np.floor(x).astype(int)
    expected = crop[y0, x0] * 0.25 + crop[y0 + 1, x0] * 0.25 + crop[y0, x0 + 1] * 0.25 + crop[y0 + 1, x0 + 1] * 0.25
    np.testing.assert_allclose(clip.images[0].permute(1, 2, 0).numpy(), expected, atol=1e-3)
    assert clip.images[0, 1].max() < 200 * 768 / (H0 - 1)  # nothing of the ego-car quarter
    s = 512 / 2048
    np.testing.assert_allclose(clip.intrinsics.numpy(), [FX * s, FY * s, (U0 + 0.5) * s - 0.5, (V0 + 0.5) * s - 0.5],
                               rtol=1e-6)
    assert clip.meta["eval_box"] == (0.0, 0.0, 768.0, 2048.0)
    assert clip.meta["eval_crop"] == "cityscapes" and clip.meta["poses_valid"] is False


def test_depth_from_disparity_as_cityscapes_encodes_it(data):
    clip = data[1]
    stored = disparity_png().astype(np.float64)
    d = (stored - 1) / 256
    expected = np.where(stored > 1, BASELINE * FX / np.where(stored > 1, d, 1), 0.0)
    got = clip.meta["eval_depth"].numpy()
    assert got.shape == SIZE
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    assert (got[:310] == 0).all() and (got[310:] > 0).all()  # p = 0 and p = 1 carry no depth
    # model-size supervision: nearest neighbour of the cropped map, values never blended
    assert set(np.unique(clip.depth.numpy()).tolist()) <= set(np.unique(got).tolist())
    rows, cols = np.floor((np.arange(192) + 0.5) * 4).astype(int), np.floor((np.arange(512) + 0.5) * 4).astype(int)
    np.testing.assert_allclose(clip.depth.numpy(), got[rows][:, cols], rtol=1e-6)


def test_neighbours_come_from_the_sequence_folder(fixture, data, capsys):
    clip = data[0]
    assert clip.meta["frames"] == [19, 15, 17, 21, 23]
    np.testing.assert_allclose(clip.images[:, 2, 5, 5].numpy(), [95, 75, 85, 105, 115])  # B = 5 frame
    with pytest.raises(ValueError, match="no complete Cityscapes test frame"):
        Cityscapes(fixture.root, frames=3, stride=1)  # frames 18 and 20 are not in the fixture
    assert "skipped 3 of 3 frames" in capsys.readouterr().err


def test_missing_frames_are_skipped_and_the_default_split_is_the_test_folder(fixture, capsys):
    data = Cityscapes(fixture.root)
    assert "skipped 1 of 3 frames" in capsys.readouterr().err
    assert [s.name for s in data.samples] == [name for _, name in fixture.complete]
    split_file = fixture.split_file
    moved = split_file.with_name("elsewhere.txt")
    split_file.rename(moved)
    try:
        listed = Cityscapes(fixture.root)  # no split file: every image of leftImg8bit/test
        assert sorted(s.name for s in listed.samples) == sorted(name for _, name in fixture.complete)
    finally:
        moved.rename(split_file)
    assert len(build_dataset(DataRequest("cityscapes", root=str(fixture.root), size=(96, 256)))) == 2


def test_bad_input(fixture, tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere"):
        Cityscapes(tmp_path / "nowhere")
    (tmp_path / "other").mkdir()
    with pytest.raises(ValueError, match="not a Cityscapes root"):
        Cityscapes(tmp_path / "other")
    with pytest.raises(ValueError, match="zero-shot 'test' split"):
        Cityscapes(fixture.root, split="train")
    bad = tmp_path / "x_camera.json"
    bad.write_text('{"intrinsic": {"fx": 1.0, "fy": 1.0, "u0": 1.0}}')
    with pytest.raises(ValueError, match=r"x_camera\.json: not a Cityscapes camera file"):
        read_camera_json(bad)
    camera = read_camera_json(fixture.root / "camera" / "test" / "berlin" / "berlin_000000_000019_camera.json")
    assert camera == {"fx": FX, "fy": FY, "u0": U0, "v0": V0, "baseline": BASELINE}
    assert torch.is_tensor(Cityscapes(fixture.root)[0].meta["eval_depth"])
