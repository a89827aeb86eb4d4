"""KITTI raw loader on a fixture tree in the published layout (tests/fixtures/kitti_raw.py)."""

import dataclasses
import json
import shutil
from collections import Counter

import numpy as np
import pytest
import torch
from fixtures.kitti_raw import (
    CALIB_CAM_TO_CAM,
    DATE,
    IMAGE_SIZE,
    TEST_DRIVE,
    devkit_matrices,
    improved_png,
    ramp_image,
    write_kitti_raw,
)

from deepv2cd.cli import main
from deepv2cd.data.kitti import KITTIRaw
from deepv2cd.data.kitti_calib import load_kitti_calibration, read_calib_file
from deepv2cd.data.kitti_oxts import imu_pose, mercator_scale, read_oxts
from deepv2cd.data.kitti_velodyne import read_velodyne
from deepv2cd.data.registry import DataRequest, build_dataset
from deepv2cd.data.splits import KittiFrame, parse_kitti_split

H0, W0 = IMAGE_SIZE


@pytest.fixture(scope="module")
def kitti(tmp_path_factory):
    return write_kitti_raw(tmp_path_factory.mktemp("kitti_raw"))


@pytest.fixture(scope="module")
def test_set(kitti):
    return KITTIRaw(kitti.root)


def _model_pixel(u, v, sx=1088 / W0, sy=300 / H0, top=108):
    """Closed form: native pixel (u, v) -> pixel of the 192 x 1088 model image (resize, then crop)."""
    return (u + 0.5) * sx - 0.5, (v + 0.5) * sy - 0.5 - top


def _native_pixel(um, vm, sx=1088 / W0, sy=300 / H0, top=108):
    """The inverse: model pixel -> native pixel coordinates it samples."""
    return (um + 0.5) / sx - 0.5, (vm + top + 0.5) / sy - 0.5


# -- split files -------------------------------------------------------------------------------------


def test_published_split_files_parse_to_their_counts(shared_data):
    splits = shared_data / "splits"
    eigen = parse_kitti_split(splits / "eigen_test_files.txt")
    benchmark = parse_kitti_split(splits / "eigen_benchmark_test_files.txt")
    deepv2d = parse_kitti_split(splits / "deepv2d_test_files_eigen.txt")
    assert (len(eigen), len(benchmark), len(deepv2d)) == (697, 652, 697)
    assert deepv2d.frames == eigen.frames  # DeepV2D's paths name the same frames
    assert eigen.frames[0] == KittiFrame("2011_09_26", "2011_09_26_drive_0002", 69, 2)
    assert set(benchmark.frames) <= set(eigen.frames)  # the Eigen frames that have an annotated map
    train = parse_kitti_split(splits / "deepv2d_train_scenes_eigen.txt")
    test_scenes = parse_kitti_split(splits / "deepv2d_test_scenes_eigen.txt")
    assert (len(train.scenes), len(test_scenes.scenes)) == (33, 28)
    assert not set(train.scenes) & set(test_scenes.scenes)
    assert {f.drive for f in eigen.frames} <= set(test_scenes.scenes)


def test_split_formats_and_bad_lines(tmp_path):
    f = tmp_path / "s.txt"
    f.write_text("2011_09_26/2011_09_26_drive_0002_sync 69 l\n"
                 "2011_09_26/2011_09_26_drive_0002_sync 0000000070 r\n"
                 "2011_09_26/2011_09_26_drive_0002_sync/image_03/data/0000000071.png\n\n")
    frames = parse_kitti_split(f).frames
    assert [(x.frame, x.camera) for x in frames] == [(69, 2), (70, 3), (71, 3)]
    f.write_text("2011_09_26/2011_09_26_drive_0002_sync 69 l\nnot a line\n")
    with pytest.raises(ValueError, match=r"s\.txt:2: cannot read 'not a line'"):
        parse_kitti_split(f)
    f.write_text("2011_09_26/2011_09_26_drive_0002_sync 69 l\n2011_09_26_drive_0001\n")
    with pytest.raises(ValueError, match="mixes frame lines and scene lines"):
        parse_kitti_split(f)
    with pytest.raises(FileNotFoundError, match="absent.txt"):
        parse_kitti_split(tmp_path / "absent.txt")


# -- calibration and geometry -----------------------------------------------------------------------


def test_calibration_reads_the_devkit_matrices(kitti):
    calib = load_kitti_calibration(kitti.root / DATE)
    ref = devkit_matrices()
    np.testing.assert_allclose(calib.P_rect, ref["P_rect_02"])
    np.testing.assert_allclose(calib.P_velo_to_image, ref["P_velo_to_image"], rtol=1e-12)
    assert calib.image_size == IMAGE_SIZE
    # The rectified camera-2 frame: K applied to T_cam_velo X is the devkit's P_velo_to_image X.
    X = np.array([12.0, -2.0, 0.3, 1.0])
    fx, fy, cx, cy = calib.intrinsics
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    np.testing.assert_allclose(K @ (calib.T_cam_velo @ X)[:3], ref["P_velo_to_image"] @ X, rtol=1e-10)


def test_intrinsics_after_resize_and_crop_are_the_closed_form_from_P_rect_02(kitti, test_set):
    clip = test_set[0]
    fx, fy, cx, cy = 7.215377e02, 7.215377e02, 6.095593e02, 1.728540e02
    sx, sy = 1088 / 1242, 300 / 375
    expected = [fx * sx, fy * sy, (cx + 0.5) * sx - 0.5, (cy + 0.5) * sy - 0.5 - 108]
    np.testing.assert_allclose(clip.intrinsics.numpy(), expected, rtol=1e-6)
    assert clip.images.shape == (5, 3, 192, 1088) and clip.depth.shape == (192, 1088)
    assert clip.meta["eval_box"] == pytest.approx((108 * 375 / 300, 0.0, 192 * 375 / 300, 1242.0))
    assert clip.meta["eval_depth"].shape == IMAGE_SIZE
    small = KITTIRaw(kitti.root, size=(96, 544))[0]
    k = 544 / 1088
    further = [expected[0] * k, expected[1] * k, (expected[2] + 0.5) * k - 0.5, (expected[3] + 0.5) * k - 0.5]
    np.testing.assert_allclose(small.intrinsics.numpy(), further, rtol=1e-6)
    assert small.meta["eval_box"] == clip.meta["eval_box"]


def _bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Sample ``image [h, w]`` at pixel coordinates (x, y), edge-clamped: the textbook bilinear formula."""
    h, w = image.shape
    x, y = np.clip(x, 0, w - 1), np.clip(y, 0, h - 1)
    x0, y0 = np.minimum(np.floor(x).astype(int), w - 2), np.minimum(np.floor(y).astype(int), h - 2)
    ax, ay = x - x0, y - y0
    return ((1 - ay) * ((1 - ax) * image[y0, x0] + ax * image[y0, x0 + 1])
            + ay * ((1 - ax) * image[y0 + 1, x0] + ax * image[y0 + 1, x0 + 1]))


def test_images_are_resized_bilinearly_cropped_and_keyframe_first(test_set):
    clip = test_set[0]  # keyframe 3: frames 3, 1, 2, 4, 5
    assert clip.meta["frame"] == 3 and clip.meta["frames"] == [3, 1, 2, 4, 5]
    np.testing.assert_allclose(clip.images[:, 2, 50, 50].numpy(), [35.0, 15.0, 25.0, 45.0, 55.0])
    native = ramp_image(3).astype(np.float64)
    rows, cols = np.meshgrid(np.arange(0, 192, 7), np.arange(0, 1088, 13), indexing="ij")
    x, y = _native_pixel(cols.astype(float), rows.astype(float))
    for channel in (0, 1):
        expected = _bilinear(native[..., channel], x, y)
        np.testing.assert_allclose(clip.images[0, channel][rows, cols].numpy(), expected, atol=1e-3)


def test_eval_box_puts_a_prediction_back_onto_the_native_pixels(test_set):
    resize_into_box = pytest.importorskip("deepv2cd.eval.runner").resize_into_box
    clip = test_set[0]
    rows, cols = np.meshgrid(np.arange(192.0), np.arange(1088.0), indexing="ij")
    x, y = _native_pixel(cols, rows)  # the native coordinates each model pixel shows
    box = clip.meta["eval_box"]
    # away from the outermost half pixel, where the resampling clamps to the edge
    r, c = np.arange(H0)[:, None], np.arange(W0)[None, :]
    inside = (r >= 136) & (r < H0 - 1) & (c >= 1) & (c < W0 - 1)
    for model_map, native_coord in ((y, r + 0 * c), (x, 0 * r + c)):
        back = resize_into_box(torch.from_numpy(model_map), box, IMAGE_SIZE).numpy()
        np.testing.assert_allclose(back[inside], native_coord[inside], atol=1e-6)


def test_velodyne_points_land_at_the_expected_pixels_nearest_first(kitti, test_set):
    clip = test_set[0]
    P = devkit_matrices()["P_velo_to_image"]
    for point, name in ((kitti.probe_velo, "probe"), (kitti.ray_velo[0], "near"), (kitti.ray_velo[1], "far")):
        h = P @ np.append(point, 1.0)
        u, v, z = h[0] / h[2], h[1] / h[2], h[2]
        um, vm = _model_pixel(u, v)
        expected_depth = z if name != "far" else (P @ np.append(kitti.ray_velo[0], 1.0))[2]
        # model-size supervision: nearest pixel, camera z, the near point hides the far one
        assert clip.depth[int(np.rint(vm)), int(np.rint(um))].item() == pytest.approx(expected_depth, abs=1e-4)
        # native evaluation map: the devkit's round(u) - 1 indexing and the velodyne x as depth
        native_depth = point[0] if name != "far" else kitti.ray_velo[0][0]
        got = clip.meta["eval_depth"][int(np.round(v)) - 1, int(np.round(u)) - 1].item()
        assert got == pytest.approx(native_depth, abs=1e-4)
    assert kitti.ray_velo[0][0] < kitti.ray_velo[1][0]


def test_lidar_supervision_lies_on_the_known_road_plane(kitti, test_set):
    clip = test_set[0]
    calib = test_set.calibration(0)
    v, u = torch.nonzero(clip.depth > 0, as_tuple=True)
    z = clip.depth[v, u].double().numpy()
    fx, fy, cx, cy = clip.intrinsics.double().numpy()
    cam = np.stack([(u.numpy() - cx) / fx * z, (v.numpy() - cy) / fy * z, z, np.ones_like(z)])
    velo = np.linalg.inv(calib.T_cam_velo) @ cam
    on_plane = np.abs(velo[2] + 1.73) < 0.1
    assert on_plane.mean() > 0.99 and (~on_plane).sum() <= 3  # the probe and the two ray points
    assert velo[0].min() > 3.5  # nothing from behind the car
    assert 1500 < len(z) < 2500


def test_protocol_ground_truth_matches_the_published_algorithm(kitti, test_set):
    """Monodepth2's generate_depth_map(vel_depth=True), written out literally here, inside the Garg crop."""
    clip = test_set[1]
    points = read_velodyne(kitti.drive_dir(TEST_DRIVE) / "velodyne_points" / "data" / f"{clip.meta['frame']:010d}.bin")
    P = devkit_matrices()["P_velo_to_image"]
    velo = points[points[:, 0] >= 0].astype(np.float64)
    velo[:, 3] = 1.0
    im = (P @ velo.T).T
    im[:, :2] /= im[:, 2:3]
    im[:, 2] = velo[:, 0]
    im[:, 0] = np.round(im[:, 0]) - 1
    im[:, 1] = np.round(im[:, 1]) - 1
    ok = (im[:, 0] >= 0) & (im[:, 1] >= 0) & (im[:, 0] < W0) & (im[:, 1] < H0)
    im = im[ok]
    ref = np.zeros(IMAGE_SIZE)
    ref[im[:, 1].astype(int), im[:, 0].astype(int)] = im[:, 2]
    inds = im[:, 1] * (W0 - 1) + im[:, 0] - 1
    for dd in [i for i, c in Counter(inds).items() if c > 1]:
        pts = np.where(inds == dd)[0]
        ref[int(im[pts[0], 1]), int(im[pts[0], 0])] = im[pts, 2].min()
    top, bottom, left, right = (np.array([0.40810811 * H0, 0.99189189 * H0, 0.03594771 * W0, 0.96405229 * W0])
                                .astype(np.int32))
    ours = clip.meta["eval_depth"].numpy()
    np.testing.assert_allclose(ours[top:bottom, left:right], ref[top:bottom, left:right], atol=1e-5)
    assert (ref > 0).sum() > 1000


# -- poses -------------------------------------------------------------------------------------------


def test_oxts_poses_of_a_straight_drive_give_the_right_relative_motion(kitti, test_set):
    m = devkit_matrices()
    R_cam_imu = m["R_rect"][:3, :3] @ m["T_cam0_velo"][:3, :3] @ m["T_velo_imu"][:3, :3]
    forward = R_cam_imu[:, 0]  # the IMU's forward axis seen from the camera
    for index in range(len(test_set)):
        clip = test_set[index]
        key = clip.meta["frame"]
        np.testing.assert_allclose(clip.poses[0].numpy(), np.eye(4), atol=1e-6)
        for j, frame in enumerate(clip.meta["frames"]):
            g = clip.poses[j].double().numpy()
            np.testing.assert_allclose(g[:3, :3], np.eye(3), atol=1e-6)
            # the camera moved step * (frame - key) along the forward axis: scene points move back
            np.testing.assert_allclose(g[:3, 3], -kitti.step * (frame - key) * forward, atol=2e-5)
    assert abs(forward[2]) > 0.999


def test_oxts_reader_mercator_scale_and_bad_file(kitti, tmp_path):
    oxts = kitti.drive_dir(TEST_DRIVE) / "oxts" / "data"
    p0, p4 = read_oxts(oxts / "0000000000.txt"), read_oxts(oxts / "0000000004.txt")
    assert p0.shape == (30,) and 48.9 < p0[0] < 49.1 and 8.3 < p0[1] < 8.5  # Karlsruhe
    scale = mercator_scale(p0[0])
    T0, T4 = imu_pose(p0, scale), imu_pose(p4, scale)
    assert np.linalg.norm(T4[:3, 3] - T0[:3, 3]) == pytest.approx(4 * kitti.step, abs=1e-5)
    bad = tmp_path / "0000000000.txt"
    bad.write_text(" ".join(["1.0"] * 29))
    with pytest.raises(ValueError, match="expected 30 OXTS values, found 29"):
        read_oxts(bad)


# -- improved ground truth, splits, windows ---------------------------------------------------------


def test_improved_ground_truth_divides_by_256_and_keeps_zero_invalid(kitti, capsys):
    data = KITTIRaw(kitti.root, gt="improved")
    assert "skipped 1 of 3" in capsys.readouterr().err  # frame 0 has no annotated map
    assert [s.keyframe for s in data.samples] == [3, 6]
    clip = data[0]
    stored = improved_png()
    native = clip.meta["eval_depth"].numpy()
    np.testing.assert_array_equal(native, stored.astype(np.float32) / 256)
    assert (native[:150] == 0).all() and (native[150:] >= 4.0).all()
    values = set(np.unique(native).tolist())
    assert set(np.unique(clip.depth.numpy()).tolist()) <= values  # nearest neighbour: no blended depths
    _, v = _native_pixel(0.0, np.arange(192.0))
    source_row = np.floor(v + 0.5).astype(int)  # the native row whose pixel holds each model row's centre
    assert (clip.depth[source_row < 150] == 0).all() and (clip.depth[source_row >= 150] > 0).all()
    assert 0 < (source_row < 150).sum() < 192
    np.testing.assert_array_equal(clip.depth[:, 0].numpy(), native[source_row, 0])
    assert clip.meta["gt"] == "improved"


def test_missing_frames_are_skipped_with_a_printed_count(kitti, capsys):
    data = KITTIRaw(kitti.root, split="test")
    err = capsys.readouterr().err
    assert f"skipped {kitti.missing_entries} of 5 entries" in err and "0000000069" in err
    assert len(data) == 3 and len(data.skipped) == kitti.missing_entries
    same = KITTIRaw(kitti.root, split_file=kitti.split_files["deepv2d"])
    assert [(s.keyframe, s.window) for s in same.samples] == [(s.keyframe, s.window) for s in data.samples]


def test_windows_are_centred_and_clamped_at_the_end_of_a_drive(test_set, kitti):
    last = kitti.frames[TEST_DRIVE] - 1
    assert [s.window for s in test_set.samples] == [(3, 1, 2, 4, 5), (6, 4, 5, 7, 8), (last, last - 2, last - 1, last,
                                                                                       last)]


def test_train_split_windows_over_every_frame_of_the_train_scenes(kitti, capsys):
    data = build_dataset(DataRequest("kitti-eigen", root=str(kitti.root), split="train", frames=3, size=(96, 544)))
    assert "2011_09_28_drive_0001" in capsys.readouterr().err  # listed scene that is not on disk
    n = kitti.frames["2011_09_26_drive_0001"]
    assert len(data) == n
    assert [s.window for s in data.samples][:2] == [(0, 0, 1), (1, 0, 2)]
    clip = data[n - 1]
    assert clip.images.shape == (3, 3, 96, 544) and clip.meta["sequence"] == "2011_09_26_drive_0001"
    improved = build_dataset(DataRequest("kitti-eigen-improved", root=str(kitti.root), split="test"))
    assert len(improved) == 2


# -- bad input ----------------------------------------------------------------------------------------


def _minimal_tree(root, cam_to_cam=CALIB_CAM_TO_CAM):
    (root / DATE / f"{TEST_DRIVE}_sync").mkdir(parents=True)
    (root / DATE / "calib_cam_to_cam.txt").write_text(cam_to_cam)
    split = root / "split.txt"
    split.write_text(f"{DATE}/{TEST_DRIVE}_sync 0000000001 l\n")
    return split


def test_bad_roots_and_calibration_files_fail_with_one_clear_error(kitti, tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere"):
        KITTIRaw(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="not a KITTI raw root"):
        KITTIRaw(tmp_path / "empty", split_file=kitti.split_files["eigen"])
    broken = "".join(line for line in CALIB_CAM_TO_CAM.splitlines(keepends=True) if not line.startswith("P_rect_02"))
    split = _minimal_tree(tmp_path / "a", broken)
    with pytest.raises(ValueError, match=r"calib_cam_to_cam\.txt: missing key 'P_rect_02'"):
        KITTIRaw(tmp_path / "a", split_file=split)
    split = _minimal_tree(tmp_path / "b")
    with pytest.raises(FileNotFoundError, match=r"calib_velo_to_cam\.txt: calibration file not found"):
        KITTIRaw(tmp_path / "b", split_file=split)
    with pytest.raises(ValueError, match="needs a split file"):
        KITTIRaw(tmp_path / "b")
    with pytest.raises(ValueError, match="split: KITTI raw has 'train'.*a validation split needs its own split file"):
        KITTIRaw(kitti.root, split="val")
    assert len(KITTIRaw(kitti.root, split="val", split_file=kitti.split_files["eigen"])) > 0
    with pytest.raises(ValueError, match="gt: expected one of"):
        KITTIRaw(kitti.root, gt="lidar")
    calib = read_calib_file(kitti.root / DATE / "calib_cam_to_cam.txt", {"P_rect_02": 12})
    with pytest.raises(ValueError, match="has 12 values, expected 9"):
        read_calib_file(kitti.root / DATE / "calib_cam_to_cam.txt", {"P_rect_02": 9})
    assert "calib_time" not in calib and calib["S_rect_02"].tolist() == [1242.0, 375.0]


def test_annotated_maps_as_unpacked_from_data_depth_annotated(kitti, tmp_path):
    """``depth_root/val/<drive>_sync/proj_depth/groundtruth/image_02``, the download's own layout."""
    src = kitti.drive_dir(TEST_DRIVE) / "proj_depth"
    dst = tmp_path / "annotated" / "val" / f"{TEST_DRIVE}_sync" / "proj_depth"
    shutil.copytree(src, dst)
    from PIL import Image

    halved = (improved_png() // 2).astype(np.uint16)
    Image.fromarray(halved).save(dst / "groundtruth" / "image_02" / "0000000003.png")
    data = KITTIRaw(kitti.root, gt="improved", depth_root=tmp_path / "annotated")
    np.testing.assert_array_equal(data[0].meta["eval_depth"].numpy(), halved.astype(np.float32) / 256)


# -- end to end ---------------------------------------------------------------------------------------


def test_deepv2cd_eval_runs_end_to_end_on_the_fixture(kitti, tmp_path, capsys):
    try:
        from deepv2cd.models import DeepV2cD, ModelConfig
    except ImportError:
        pytest.skip("the model (deepv2cd.models.DeepV2cD) is not available")
    torch.manual_seed(0)
    config = dataclasses.replace(ModelConfig.preset("cpu"), height=64, width=256, frames=3, iterations=1)
    DeepV2cD(config).save(tmp_path / "tiny")  # untrained: this checks the pipeline, not the numbers
    out = tmp_path / "eval"
    assert main(["eval", "--checkpoint", str(tmp_path / "tiny"), "--data", "kitti-eigen", "--root", str(kitti.root),
                 "--out", str(out), "--samples", "1", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "skipped 2 of 5 entries" in captured.err and "protocol: kitti-eigen" in captured.out
    results = json.loads((out / "metrics.json").read_text())
    assert results["count"] == 3 and results["protocol"]["crop"] == "garg"
    assert 0 < results["depth"]["abs_rel"] < 10 and (out / "report.html").is_file()


def test_a_model_of_another_aspect_sees_the_camera_s_own_proportions(kitti):
    from deepv2cd.data.view import ModelView

    native_K = load_kitti_calibration(kitti.root / DATE, 2).intrinsics
    for size, box in (((96, 320), (375 - 373, 0, 373, 1242)), ((64, 192), (0, (1242 - 1125) // 2, 375, 1125))):
        view = ModelView.kitti((H0, W0), size)
        assert view.crop == box and view.resize is None
        clip = KITTIRaw(kitti.root, size=size)[0]
        fx, fy = clip.intrinsics[:2].double().numpy()
        # square pixels stay square (up to the rounding of the crop to whole rows or columns)
        assert fx / fy == pytest.approx(native_K[0] / native_K[1], rel=0.003)
        top, left, h, w = box
        assert clip.meta["eval_box"] == pytest.approx((top, left, h, w))
    # DeepV2D's aspect keeps DeepV2D's resize-and-crop
    assert ModelView.kitti((H0, W0), (96, 544)).resize == (300, 1088)


def test_alignment_frames_are_the_same_view_at_three_times_the_size(kitti):
    """alignment_scale: the clip also carries its frames at 3x the model's size in the same view,
    averaged from the native image: shrunk back to the model's size they match the frames the
    networks see, and the intrinsics of the two sizes are related by the resize alone."""
    from deepv2cd.data.raster import resize_antialiased

    clip = KITTIRaw(kitti.root, size=(64, 192), alignment_scale=3)[0]
    big = clip.meta["alignment_images"]
    assert big.shape == (5, 3, 192, 576)
    # the same view: shrunk to 64 x 192 by the same averaging resize they agree with the loader's
    # bilinear frames up to the difference of the two filters
    back = resize_antialiased(big, (64, 192))
    assert (back - clip.images).abs().mean() < 3.0
    # a DeepV2D-sized model cannot get more detail than the 1088-wide resize it crops from
    deep = KITTIRaw(kitti.root, alignment_scale=3)[0]
    assert deep.meta["alignment_images"].shape[-2:] == (192, 1088)
    assert "alignment_images" not in KITTIRaw(kitti.root, size=(64, 192))[0].meta
    with pytest.raises(ValueError, match="alignment_scale"):
        KITTIRaw(kitti.root, alignment_scale=0.5)


def test_eval_aligns_the_poses_on_the_larger_kitti_frames(kitti, tmp_path):
    from deepv2cd.models import DeepV2cD, ModelConfig

    torch.manual_seed(0)
    config = dataclasses.replace(ModelConfig.preset("cpu"), height=64, width=192, frames=3, iterations=1,
                                 photometric_refinement=True, refinement_scale=3.0)
    DeepV2cD(config).save(tmp_path / "tiny")
    # five-point poses match the frames as large as the drive's 375 rows allow (1280 / 192 = 6.7 x
    # the network's size at most), the refinement aligns them at 3 x
    for flag, source, size in (("--refine-poses", "network", [192, 576]), ("--no-refine-poses", "network", None),
                               ("--no-refine-poses", "five-point", [375, 1125])):
        out = tmp_path / f"{flag}{source}"
        assert main(["eval", "--checkpoint", str(tmp_path / "tiny"), "--data", "kitti-eigen", "--root",
                     str(kitti.root), "--out", str(out), "--no-report", "--no-progress", "--limit", "1", flag,
                     "--pose-source", source]) == 0
        protocol = json.loads((out / "metrics.json").read_text())["protocol"]
        assert protocol["alignment_size"] == size and protocol["size"] == [64, 192]
        assert protocol["pose_source"] == source
