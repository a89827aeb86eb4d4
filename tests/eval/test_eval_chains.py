"""Tracks continued through the frame between: the shift that orders the frames, the tracks, the poses."""

import math

import numpy as np
import pytest
import torch

cv2 = pytest.importorskip("cv2", reason="classical poses need OpenCV (pip install opencv-python-headless)")

from deepv2cd.data import SynthRoom  # noqa: E402
from deepv2cd.eval.chains import MIN_BRIDGED_SHIFT_PX, KeyframeTracks, image_shift  # noqa: E402
from deepv2cd.eval.classical import rotation_deg, tracked_pose  # noqa: E402
from deepv2cd.eval.tracking import extend_tracks, track_corners  # noqa: E402
from deepv2cd.models.five_point import five_point_poses  # noqa: E402


def _panorama(width: int = 560, height: int = 240, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (height, width)), (0, 0), 2.0)
    return np.uint8(np.rint(200 * (texture - texture.min()) / np.ptp(texture) + 20))


def _views(offsets, width: int = 320) -> list[np.ndarray]:
    """Windows of one texture, ``offsets`` pixels to the right of its middle: a camera panning."""
    pano = _panorama()
    middle = (pano.shape[1] - width) // 2
    return [np.ascontiguousarray(pano[:, middle + dx:middle + dx + width]) for dx in offsets]


@pytest.mark.parametrize("dx, dy", [(12, 0), (-25, 9), (0, -31), (0, 0)])
def test_image_shift_finds_a_known_shift(dx, dy):
    g = _panorama(320, 240)
    moved = np.roll(np.roll(g, dy, axis=0), dx, axis=1)
    assert abs(image_shift(g, moved) - math.hypot(dx, dy)) < 1.0
    # the frames shrunk by 2 (160 px) hold it to a pixel of the frames as given
    assert abs(image_shift(g, moved, width=320) - math.hypot(dx, dy)) < 0.5


def test_image_shift_bad_input():
    with pytest.raises(ValueError, match="same size"):
        image_shift(np.zeros((240, 320), np.uint8), np.zeros((240, 300), np.uint8))


def test_tracks_extended_into_a_third_frame_follow_the_known_motion():
    a, b, c = _views([0, 9, 23])  # the picture moves 9 px left, then 14 more
    p0, p1 = track_corners(a, b)
    kept, p2 = extend_tracks(b, c, p1)
    assert len(p0) > 300 and kept.mean() > 0.9
    error = np.linalg.norm(p2[kept] - (p0[kept] - [23.0, 0.0]), axis=1)
    assert np.median(error) < 0.05 and np.quantile(error, 0.95) < 0.2
    # smoothed as the tracks' second pass is, the same motion
    kept, p2 = extend_tracks(b, c, p1, smoothing=2.0)
    assert kept.mean() > 0.9 and np.median(np.linalg.norm(p2[kept] - (p0[kept] - [23.0, 0.0]), axis=1)) < 0.1
    none, empty = extend_tracks(b, c, np.zeros((0, 2)))
    assert none.shape == (0,) and empty.shape == (0, 2)


@pytest.mark.parametrize("order", ["time", "keyframe first"])
def test_a_neighbour_is_tracked_through_the_frame_between_in_any_clip_order(order):
    # a pan of 40 px a frame: frames two away lie 80 px from the keyframe, the frame between halves that
    offsets = [-80, -40, 0, 40, 80] if order == "time" else [0, -80, -40, 40, 80]
    keyframe = offsets.index(0)
    tracks = KeyframeTracks(_views(offsets), keyframe, (300.0, 300.0, 159.5, 119.5))
    expected = {offsets.index(-80): offsets.index(-40), offsets.index(80): offsets.index(40),
                offsets.index(-40): None, offsets.index(40): None}  # nothing lies between the keyframe and these
    assert {j: tracks.bridge(j) for j in expected} == expected
    # frames a few pixels apart are tracked directly
    near = KeyframeTracks(_views([0, 3, 6]), 0, (300.0, 300.0, 159.5, 119.5))
    assert near.shift(0, 2) < MIN_BRIDGED_SHIFT_PX and near.bridge(2) is None
    with pytest.raises(ValueError, match="keyframe"):
        KeyframeTracks(_views([0, 3]), 2, (300.0, 300.0, 159.5, 119.5))
    with pytest.raises(ValueError, match="neighbour"):
        tracks.pose(keyframe)
    with pytest.raises(ValueError, match="neighbour"):
        tracks.through(keyframe)


@pytest.fixture(scope="module")
def blurred_turn():
    # a hand-held camera turning about 6.5 degrees and stepping 9 cm a frame, every frame blurred by
    # 11 px in its own direction; keyframe first, then the others in time order (frames 1 and 4 lie
    # 13 degrees and 18 cm away)
    from kornia.filters import motion_blur

    clip = SynthRoom(1, frames=5, size=(480, 640), seed=7, motion="free")[0]
    angles = np.random.default_rng(7).uniform(0, 180, 5)
    blurred = torch.cat([motion_blur(im[None], 11, float(a), 0.0) for im, a in zip(clip.images, angles)])
    frames = [np.uint8(np.clip(np.rint(im.permute(1, 2, 0).numpy()), 0, 255)) for im in blurred]
    return clip, frames


def test_tracks_through_the_frame_between_pose_a_wide_blurred_turn(blurred_turn):
    clip, frames = blurred_turn
    K, G = clip.intrinsics.double().numpy(), clip.poses.double().numpy()
    tracks = KeyframeTracks(frames, 0, K)
    for j, between in ((1, 2), (4, 3)):
        truth = G[j] @ np.linalg.inv(G[0])
        assert rotation_deg(truth, np.eye(4)) > 12.0
        # straight across the turn few corners survive or agree: 23 of 26 and 80 of 115 tracks
        assert not tracked_pose(frames[0], frames[j], K).reliable
        ref = tracks.pose(j)
        assert tracks.through(j) == between
        assert ref.reliable and ref.inliers > 150
        assert rotation_deg(truth, ref.pose) < 1.0  # 0.14 and 0.52
    assert tracks.through(2) is None and tracks.through(3) is None


def test_five_point_poses_take_the_continued_tracks_and_say_so(blurred_turn):
    clip, frames = blurred_turn
    images = torch.from_numpy(np.stack(frames)).permute(0, 3, 1, 2).float()
    depth = clip.depth[0] if clip.depth.dim() == 3 else clip.depth
    poses, rows = five_point_poses(images, clip.intrinsics, depth.float(), torch.eye(4).repeat(5, 1, 1))
    by_frame = {row["frame"]: row for row in rows}
    for j, between in ((1, 2), (4, 3)):
        assert by_frame[j]["used"] and by_frame[j]["matcher"] == "tracks" and by_frame[j]["through"] == between
        truth = clip.poses[j].double() @ torch.linalg.inv(clip.poses[0].double())
        assert rotation_deg(truth.numpy(), poses[j].double().numpy()) < 1.0
