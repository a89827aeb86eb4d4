"""KITTI 2015 loader on a fixture tree in the published layout (tests/fixtures/kitti2015.py)."""

import dataclasses
import json

import numpy as np
import pytest
import torch
from fixtures.kitti2015 import FX, disparity_png, obj_map, write_kitti2015
from fixtures.kitti_raw import IMAGE_SIZE

from deepv2cd.cli import main
from deepv2cd.data.kitti2015 import KITTI2015
from deepv2cd.data.registry import DataRequest, build_dataset

H0, W0 = IMAGE_SIZE


@pytest.fixture(scope="module")
def fixture(tmp_path_factory):
    return write_kitti2015(tmp_path_factory.mktemp("kitti2015"))


@pytest.fixture(scope="module")
def data(fixture):
    return KITTI2015(fixture.root)


def _nearest_source(size=(192, 1088)):
    """Closed form: the native (row, col) each model pixel takes under resize to 300 x 1088, crop 108, resize."""
    H, W = size
    r = np.arange(H)[:, None]
    c = np.arange(W)[None, :]
    rows_300 = np.floor((r + 0.5) * 192 / H).astype(int) + 108
    cols_1088 = np.floor((c + 0.5) * 1088 / W).astype(int)
    return np.floor((rows_300 + 0.5) * H0 / 300).astype(int), np.floor((cols_1088 + 0.5) * W0 / 1088).astype(int)


def test_depth_is_fx_times_baseline_over_disparity(fixture, data):
    for index, scene in enumerate(fixture.complete):
        clip = data[index]
        stored = disparity_png(scene).astype(np.float64)
        disparity = stored / 256.0
        expected = np.where(stored > 0, FX * 0.54 / np.where(stored > 0, disparity, 1), 0.0)
        np.testing.assert_allclose(clip.meta["eval_depth"].numpy(), expected, rtol=1e-6)
        assert (clip.meta["eval_depth"][:120] == 0).all()
        rows, cols = _nearest_source()
        np.testing.assert_allclose(clip.depth.numpy(), expected[rows, cols], rtol=1e-6)


def test_dynamic_mask_is_obj_map_above_zero(fixture, data):
    clip = data[1]
    objects = obj_map(fixture.complete[1])
    np.testing.assert_array_equal(clip.meta["eval_dynamic"].numpy(), objects > 0)
    assert clip.dynamic.dtype == torch.bool and clip.dynamic.shape == (192, 1088)
    rows, cols = _nearest_source()
    np.testing.assert_array_equal(clip.dynamic.numpy(), objects[rows, cols] > 0)
    assert 0.05 < clip.dynamic.float().mean() < 0.5


def test_view_intrinsics_window_and_meta(fixture, data):
    clip = data[0]
    sx, sy = 1088 / W0, 300 / H0
    expected = [FX * sx, FX * sy, (6.095593e02 + 0.5) * sx - 0.5, (1.728540e02 + 0.5) * sy - 0.5 - 108]
    np.testing.assert_allclose(clip.intrinsics.numpy(), expected, rtol=1e-6)
    assert clip.meta["frames"] == [10, 8, 9, 11, 12]
    np.testing.assert_allclose(clip.images[:, 2, 10, 10].numpy(), [105, 85, 95, 115, 125])  # B = 10 k + 5
    assert clip.meta["eval_box"] == pytest.approx((135.0, 0.0, 240.0, 1242.0))
    assert clip.meta["poses_valid"] is False and torch.equal(clip.poses, torch.eye(4).repeat(5, 1, 1))
    assert clip.meta["sequence"] == "000000" and clip.meta["eval_crop"] == "garg"


def test_incomplete_frames_are_skipped_with_a_count(fixture, capsys):
    data = KITTI2015(fixture.root, frames=3)
    assert "skipped 1 of 3 frames" in capsys.readouterr().err
    assert len(data) == 2 and data[0].images.shape == (3, 3, 192, 1088)
    assert len(KITTI2015(fixture.root, frames=1)) == 3  # the keyframe alone exists for every scene


def test_bad_input(fixture, tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere"):
        KITTI2015(tmp_path / "nowhere")
    (tmp_path / "other").mkdir()
    with pytest.raises(ValueError, match="not a KITTI 2015 root"):
        KITTI2015(tmp_path / "other")
    with pytest.raises(ValueError, match="split"):
        build_dataset(DataRequest("kitti2015", root=str(fixture.root), split="train"))
    calib = fixture.root / "training" / "calib_cam_to_cam" / "000001.txt"
    text = calib.read_text()
    try:
        calib.write_text("".join(x for x in text.splitlines(keepends=True) if not x.startswith("P_rect_02")))
        with pytest.raises(ValueError, match=r"000001\.txt: missing key 'P_rect_02'"):
            KITTI2015(fixture.root)[1]
    finally:
        calib.write_text(text)


def test_deepv2cd_eval_on_kitti2015_reports_dynamic_and_static(fixture, tmp_path, capsys):
    try:
        from deepv2cd.models import DeepV2cD, ModelConfig
    except ImportError:
        pytest.skip("the model (deepv2cd.models.DeepV2cD) is not available")
    torch.manual_seed(0)
    config = dataclasses.replace(ModelConfig.preset("cpu"), height=64, width=256, frames=3, iterations=1)
    DeepV2cD(config).save(tmp_path / "tiny")  # untrained: this checks the pipeline, not the numbers
    out = tmp_path / "eval"
    assert main(["eval", "--checkpoint", str(tmp_path / "tiny"), "--data", "kitti2015", "--root", str(fixture.root),
                 "--out", str(out), "--no-report", "--no-progress"]) == 0
    capsys.readouterr()
    results = json.loads((out / "metrics.json").read_text())
    assert results["count"] == 2
    assert set(results["regions"]) >= {"dynamic", "static"}
