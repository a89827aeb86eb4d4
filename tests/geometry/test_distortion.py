"""Undistortion against OpenCV's initUndistortRectifyMap / remap and closed forms."""

import numpy as np
import pytest
import torch

from deepv2cd.geometry.distortion import distortion_map, has_distortion, undistort_image

K_FR1 = (517.3, 516.5, 318.6, 255.3)
D_FR1 = (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)  # TUM RGB-D's published Freiburg 1 colour camera


def _cv2():
    return pytest.importorskip("cv2", reason="the OpenCV reference needs opencv (pip install opencv-python-headless)")


def _maps(size, K, dist):
    cv2 = _cv2()
    Km = np.array([[K[0], 0, K[2]], [0, K[1], K[3]], [0, 0, 1]])
    return cv2.initUndistortRectifyMap(Km, np.array(dist), None, Km, (size[1], size[0]), cv2.CV_32FC1)


def test_distortion_map_matches_opencv():
    mx, my = _maps((480, 640), K_FR1, D_FR1)
    m = distortion_map((480, 640), K_FR1, D_FR1).numpy()
    assert np.abs(m[..., 0] - mx).max() < 1e-3 and np.abs(m[..., 1] - my).max() < 1e-3
    # a corner of the pinhole image is seen 37 pixels further out, the principal point where it is
    assert 30 < np.hypot(*(m[0, 639] - [639, 0])) < 45
    cu, cv = round(K_FR1[2]), round(K_FR1[3])
    assert np.hypot(*(m[cv, cu] - [cu, cv])) < 0.01


def test_undistort_image_matches_opencv_remap_on_a_smooth_image():
    cv2 = _cv2()
    v, u = np.mgrid[0:120, 0:160].astype(np.float32)
    image = (127 + 60 * np.sin(u / 9.0) * np.cos(v / 7.0)).astype(np.float32)
    K = tuple(k / 4 for k in K_FR1)
    mx, my = _maps((120, 160), K, D_FR1)
    ref = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    out, valid = undistort_image(torch.from_numpy(image)[None], K, D_FR1)
    inner = valid.numpy() & (mx > 1) & (mx < 158) & (my > 1) & (my < 118)
    # OpenCV interpolates with 1/32-pixel weights: agreement to its quantisation
    assert np.abs(out[0].numpy() - ref)[inner].max() < 0.5
    assert 0.85 < valid.float().mean() < 1.0
    assert (out[0][~valid] == 0).all()


def test_nearest_mode_only_moves_values_and_zero_distortion_is_the_identity():
    depth = torch.rand(1, 48, 64) * 5
    depth[:, 10:20, 10:30] = 0
    out, valid = undistort_image(depth, [60.0, 60.0, 31.5, 23.5], (0.1, -0.05, 0.0, 0.0), mode="nearest")
    values = set(depth.flatten().tolist()) | {0.0}
    assert set(out[valid[None]].flatten().tolist()) <= values
    same, all_valid = undistort_image(depth, [60.0, 60.0, 31.5, 23.5], (0.0, 0.0, 0.0, 0.0), mode="nearest")
    assert torch.equal(same, depth) and all_valid.all()
    assert not has_distortion(None) and not has_distortion([0, 0, 0, 0, 0]) and has_distortion(D_FR1)


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="distortion: expected"):
        distortion_map((4, 4), [2.0, 2.0, 1.5, 1.5], [0.1, 0.2])
    with pytest.raises(ValueError, match="mode"):
        undistort_image(torch.zeros(1, 4, 4), [2.0, 2.0, 1.5, 1.5], D_FR1, mode="cubic")
    with pytest.raises(ValueError, match="image: expected"):
        undistort_image(torch.zeros(4, 4), [2.0, 2.0, 1.5, 1.5], D_FR1)
