"""The classical two-view reference against SynthDrive's true poses, and its inputs."""

import math
import sys

import numpy as np
import pytest
import torch

pytest.importorskip("cv2", reason="classical poses need OpenCV (pip install opencv-python-headless)")

from deepv2cd.data.registry import DataRequest, build_dataset  # noqa: E402
from deepv2cd.eval.classical import (  # noqa: E402
    direction_deg,
    five_point_pose,
    pose_from_matches,
    reference_agreement,
    rotation_deg,
    track_corners,
    tracked_pose,
)


@pytest.fixture(scope="module")
def drive_clips():
    # 3x the driving model's size: the classical pipeline needs the detail
    ds = build_dataset(DataRequest(name="synthdrive", split="test", frames=3, size=(192, 576), limit=2))
    return [ds[i] for i in range(len(ds))]


@pytest.mark.parametrize("solver", [five_point_pose, tracked_pose])
def test_five_point_pose_recovers_the_true_relative_pose(drive_clips, solver):
    for clip in drive_clips:
        for j in (1, 2):
            ref = solver(clip.images[0], clip.images[j], clip.intrinsics)
            assert ref.matcher == ("sift" if solver is five_point_pose else "tracks")
            truth = (clip.poses[j] @ torch.linalg.inv(clip.poses[0])).double().numpy()
            assert ref.reliable, (ref.inliers, ref.matches)
            assert abs(np.linalg.norm(ref.pose[:3, 3]) - 1) < 1e-9
            # the inverse convention would be off by twice the turn (0.25-0.6 degrees here) and point
            # the translation backwards
            assert rotation_deg(truth, ref.pose) < 0.35
            assert direction_deg(truth, ref.pose) < 6.0


def _shifted_texture(shift, gain: float = 1.0, offset: float = 0.0):
    import cv2

    rng = np.random.default_rng(0)
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (240, 320)), (0, 0), 2.0)
    texture = 200 * (texture - texture.min()) / np.ptp(texture) + 20
    moved = cv2.warpAffine(texture, np.float64([[1, 0, shift[0]], [0, 1, shift[1]]]), (320, 240),
                           flags=cv2.INTER_CUBIC)
    return np.uint8(np.rint(texture)), np.uint8(np.rint(np.clip(gain * moved + offset, 0, 255)))


@pytest.mark.parametrize("gain, offset", [(1.0, 0.0), (1.25, 0.0), (0.7, 0.0), (1.0, 30.0), (0.8, -10.0)])
def test_tracked_corners_follow_a_known_shift_through_a_change_of_exposure(gain, offset):
    # brightness constancy breaks under a new exposure: without the neighbour's levels mapped onto the
    # keyframe's, the tracks of these were 0.34-0.63 px off (median) where they are 0.05 px off
    shift = np.array([3.25, -1.5])
    key, other = _shifted_texture(shift, gain, offset)
    p0, p1 = track_corners(key, other)
    inside = (p0[:, 0] > 8) & (p0[:, 0] < 308) & (p0[:, 1] > 8) & (p0[:, 1] < 228)
    assert inside.sum() > 500
    error = np.linalg.norm(p1[inside] - p0[inside] - shift, axis=1)
    assert np.median(error) < 0.05 and np.quantile(error, 0.95) < 0.2


def test_exposure_changed_reads_the_levels_around_the_tracks_not_their_blur():
    import cv2

    from deepv2cd.eval.tracking import exposure_changed, local_contrast

    key, _ = _shifted_texture((0.0, 0.0))
    rng = np.random.default_rng(1)
    points = rng.uniform(10, 230, (400, 2))
    assert not exposure_changed(key, key, points, points)
    blurred = cv2.GaussianBlur(key, (0, 0), 2.0)  # motion blur changes the contrast, not the means
    assert not exposure_changed(key, blurred, points, points)
    for gain, offset in ((1.1, 0.0), (1.0, 8.0), (0.8, 10.0)):
        changed = np.uint8(np.clip(gain * key.astype(float) + offset, 0, 255))
        assert exposure_changed(key, changed, points, points), (gain, offset)
        # the local contrast is the same whatever the exposure (to a grey level or two of rounding)
        assert np.abs(local_contrast(changed).astype(int) - local_contrast(key)).max() <= 2
    flat = np.full((240, 320), 128, np.uint8)
    assert np.array_equal(local_contrast(flat), flat)


def test_tracked_corners_bad_input():
    p0, p1 = track_corners(*_shifted_texture((3.25, -1.5)))
    # no structure, no corners: no pose, and a clear error for frames of different sizes
    flat = np.full((120, 160), 128, np.uint8)
    assert tracked_pose(flat, flat, (100.0, 100.0, 80.0, 60.0)).pose is None
    with pytest.raises(ValueError, match="same size"):
        track_corners(flat, np.full((120, 161), 128, np.uint8))
    with pytest.raises(ValueError, match="as many"):
        pose_from_matches(p0[:10], p1[:9], (100.0, 100.0, 80.0, 60.0))


def test_rotation_and_direction_angles_closed_form():
    c, s = math.cos(math.radians(3.0)), math.sin(math.radians(3.0))
    a = np.eye(4)
    b = np.eye(4)
    b[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    assert rotation_deg(a, b) == pytest.approx(3.0, abs=1e-9)
    a[:3, 3], b[:3, 3] = [0, 0, 1], [1, 0, 1]
    assert direction_deg(a, b) == pytest.approx(45.0, abs=1e-9)
    b[:3, 3] = 0
    assert math.isnan(direction_deg(a, b))


def test_reference_agreement_scores_truth_better_than_identity(drive_clips):
    clip = drive_clips[0]
    identity = torch.eye(4).expand(3, 4, 4)
    rows = reference_agreement(clip.images, clip.intrinsics, {"truth": clip.poses, "identity": identity})
    assert [r["frame"] for r in rows] == [1, 2]
    for r in rows:
        assert r["identity_rot_deg"] == pytest.approx(r["reference_rotation_deg"], abs=1e-6)
        assert r["truth_rot_deg"] < 0.5 * r["identity_rot_deg"]
        assert math.isnan(r["identity_dir_deg"])
        assert r["truth_dir_deg"] < 6.0


def test_bad_inputs_are_named(drive_clips):
    clip = drive_clips[0]
    with pytest.raises(ValueError, match="same size"):
        five_point_pose(clip.images[0], clip.images[1, :, :96], clip.intrinsics)
    with pytest.raises(ValueError, match="K: expected"):
        five_point_pose(clip.images[0], clip.images[1], [1.0, 2.0])
    with pytest.raises(ValueError, match=r"poses\['p'\]: expected \[3, 4, 4\]"):
        reference_agreement(clip.images, clip.intrinsics, {"p": clip.poses[:2]})
    blank = torch.zeros(3, 64, 64)
    assert five_point_pose(blank, blank, [50.0, 50.0, 32.0, 32.0]).pose is None


def test_missing_opencv_is_one_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "cv2", None)
    with pytest.raises(ImportError, match="pip install opencv-python-headless"):
        five_point_pose(np.zeros((8, 8), np.uint8), np.zeros((8, 8), np.uint8), [4.0, 4.0, 4.0, 4.0])


def test_sift_features_of_a_frame_seen_again_come_from_the_cache(drive_clips, monkeypatch):
    """A frame matched in a second window is not described again; another frame is; the cache is bounded."""
    import cv2

    from deepv2cd.eval import classical

    calls = []
    real = cv2.SIFT_create
    monkeypatch.setattr(cv2, "SIFT_create", lambda *a: calls.append(a) or real(*a))
    monkeypatch.setattr(classical, "_feature_cache", type(classical._feature_cache)())
    image = drive_clips[0].images[0]
    first = classical.sift_features(image)
    again = classical.sift_features(image.clone())  # the same pixels in another tensor
    assert len(calls) == 1 and again[0] is first[0] and not first[1].flags.writeable
    other = classical.sift_features(drive_clips[0].images[1])
    assert len(calls) == 2 and (other[0].shape != first[0].shape or not np.array_equal(other[0], first[0]))
    for k in range(classical.FEATURE_CACHE_FRAMES + 3):
        classical.sift_features(torch.full((3, 24, 32), float(k)))
    assert len(classical._feature_cache) == classical.FEATURE_CACHE_FRAMES
    classical.sift_features(image)  # pushed out by the newer frames: described again
    assert len(calls) == 2 + classical.FEATURE_CACHE_FRAMES + 3 + 1


def test_reliable_asks_more_of_sift_matches_than_of_tracks_that_agree():
    from deepv2cd.eval.classical import FivePointPose

    g = np.eye(4)
    assert FivePointPose(g, 200, 100).reliable and not FivePointPose(g, 201, 100).reliable  # half the matches
    assert not FivePointPose(g, 94, 89).reliable  # SIFT: too few
    assert FivePointPose(g, 94, 89, matcher="tracks").reliable  # tracks almost all in agreement
    assert not FivePointPose(g, 120, 89, matcher="tracks").reliable
    assert not FivePointPose(g, 50, 49, matcher="tracks").reliable
    assert not FivePointPose(None, 94, 89, matcher="tracks").reliable


def _turn_with_a_short_step(seed: int, K=(525.0, 525.0, 319.5, 239.5), n: int = 1500):
    """Matches of a hand-held turn of 7 degrees with a 1 cm step, tracked to 0.03 px, 2 % outliers."""
    import cv2

    rng = np.random.default_rng(seed)
    x, y, z = rng.uniform(0, 640, n), rng.uniform(0, 480, n), rng.uniform(1.5, 6.0, n)
    X = np.stack([(x - K[2]) / K[0] * z, (y - K[3]) / K[1] * z, z], 1)
    axis = rng.normal(size=3) * (1.0, 1.0, 0.2)
    g = np.eye(4)
    g[:3, :3] = cv2.Rodrigues(axis / np.linalg.norm(axis) * math.radians(7.0))[0]
    step = rng.normal(size=3)
    g[:3, 3] = step / np.linalg.norm(step) * 0.01
    Y = X @ g[:3, :3].T + g[:3, 3]
    seen = np.stack([Y[:, 0] / Y[:, 2] * K[0] + K[2], Y[:, 1] / Y[:, 2] * K[1] + K[3]], 1)
    p0 = np.stack([x, y], 1) + rng.normal(0, 0.03, (n, 2))
    p1 = seen + rng.normal(0, 0.03, (n, 2))
    wrong = rng.random(n) < 0.02
    p1[wrong] += rng.uniform(-30, 30, (int(wrong.sum()), 2))
    inside = (seen[:, 0] > 0) & (seen[:, 0] < 640) & (seen[:, 1] > 0) & (seen[:, 1] < 480)
    return p0[inside], p1[inside], g, wrong[inside], K


def test_precise_matches_of_a_turn_with_a_short_step_give_its_direction():
    # within RANSAC's 1 px a wrong translation traded for a slightly wrong turn keeps as many of these
    # matches as the truth: the 1 px run alone left 2 of these 12 pairs 82 and 138 degrees off
    errors = []
    for seed in range(12):
        p0, p1, truth, wrong, K = _turn_with_a_short_step(seed)
        ref = pose_from_matches(p0, p1, K)
        errors.append((rotation_deg(truth, ref.pose), direction_deg(ref.pose, truth)))
        # the inliers are still those within 1 px of the winner: every true match, and the few outliers
        # that happen to fall within 1 px of their epipolar line (about one in fifteen)
        assert ref.inliers >= 0.99 * (~wrong).sum() and ref.inliers <= (~wrong).sum() + wrong.sum() // 4
    errors = np.array(errors)
    assert errors[:, 0].max() < 0.02 and errors[:, 1].max() < 2.5, errors.round(2)
    assert errors[:, 1].mean() < 0.8


def test_sampson_distance_and_the_robust_cost_closed_form():
    from deepv2cd.eval.classical import robust_epipolar_cost, sampson_distance

    E = np.array([[0.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # a sideways step: matches stay on their row
    K = np.eye(3)
    p0 = np.array([[0.0, 0.0], [1.0, 2.0], [3.0, -1.0]])
    p1 = p0 + np.array([[0.7, 0.0], [-2.0, 0.5], [4.0, 3.0]])  # 0, 0.5 and 3 px off their row
    d = sampson_distance(p0, p1, E)
    np.testing.assert_allclose(d, np.array([0.0, 0.5, 3.0]) / math.sqrt(2), atol=1e-12)
    np.testing.assert_allclose(robust_epipolar_cost(p0, p1, E, K, 0.5), np.log1p((d / 0.5) ** 2).sum())
    assert robust_epipolar_cost(p0, p1, 3.0 * E, K, 0.5) == pytest.approx(robust_epipolar_cost(p0, p1, E, K, 0.5))
    assert np.isnan(sampson_distance(p0, p1, np.zeros((3, 3)))).all()


def test_truncated_cost_and_the_selection_by_matcher_closed_form():
    from deepv2cd.eval.classical import robust_epipolar_cost, sampson_distance, selection_cost, truncated_epipolar_cost

    E = np.array([[0.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    K = np.eye(3)
    p0 = np.array([[0.0, 0.0], [1.0, 2.0], [3.0, -1.0]])
    p1 = p0 + np.array([[0.7, 0.0], [-0.2, 0.2], [4.0, 3.0]])  # 0, 0.2 and 3 px off their row
    d = sampson_distance(p0, p1, E)
    assert truncated_epipolar_cost(p0, p1, E, K, 0.25) == pytest.approx(d[1] ** 2 + 0.25 ** 2)
    assert selection_cost(p0, p1, E, K, 1.0, "tracks") == pytest.approx(truncated_epipolar_cost(p0, p1, E, K, 0.25))
    assert selection_cost(p0, p1, E, K, 1.0, "sift") == pytest.approx(robust_epipolar_cost(p0, p1, E, K, 0.5))
    with pytest.raises(ValueError, match="matcher: expected one of"):
        selection_cost(p0, p1, E, K, 1.0, "orb")
    with pytest.raises(ValueError, match="matcher: expected one of"):
        pose_from_matches(p0, p1, K, matcher="orb")


def _walk_past_a_mover(seed: int, K=(525.0, 525.0, 319.5, 239.5), n: int = 1500, noise: float = 0.05):
    """Tracks of a camera stepping 9 cm ahead (turning 0.5 degrees) past a person-sized block that
    walks 4 cm: 30 % of the tracks, at 2 m, on the block."""
    import cv2

    rng = np.random.default_rng(seed)
    x, y, z = rng.uniform(0, 640, n), rng.uniform(0, 480, n), rng.uniform(1.5, 4.0, n)
    mover = rng.random(n) < 0.3
    m = int(mover.sum())
    x[mover], y[mover], z[mover] = rng.uniform(120, 300, m), rng.uniform(40, 440, m), rng.uniform(1.9, 2.1, m)
    X = np.stack([(x - K[2]) / K[0] * z, (y - K[3]) / K[1] * z, z], 1)
    g = np.eye(4)
    axis = rng.normal(size=3)
    g[:3, :3] = cv2.Rodrigues(axis / np.linalg.norm(axis) * math.radians(0.5))[0]
    step = np.array([0.0, 0.0, -1.0]) + rng.normal(0, 0.3, 3)
    g[:3, 3] = step / np.linalg.norm(step) * 0.09
    walk = rng.normal(size=3) * (1.0, 0.1, 0.3)
    X[mover] += walk / np.linalg.norm(walk) * 0.04
    Y = X @ g[:3, :3].T + g[:3, 3]
    seen = np.stack([Y[:, 0] / Y[:, 2] * K[0] + K[2], Y[:, 1] / Y[:, 2] * K[1] + K[3]], 1)
    p0 = np.stack([x, y], 1) + rng.normal(0, noise, (n, 2))
    p1 = seen + rng.normal(0, noise, (n, 2))
    inside = (seen[:, 0] > 0) & (seen[:, 0] < 640) & (seen[:, 1] > 0) & (seen[:, 1] < 480)
    return p0[inside], p1[inside], g, K


def test_tracks_of_a_walk_past_a_moving_person_give_the_camera_pose_not_a_blend():
    # within 1 px a pose between the camera's and the walker's motion keeps more tracks than the
    # truth (the static ones 0.4 px off, the walker's within); the tight truncated cost tracks are
    # picked by holds to the static ones. Cauchy's cost (SIFT's) takes the blend on these scenes.
    tracked, blended = [], []
    for seed in range(12):
        p0, p1, truth, K = _walk_past_a_mover(seed)
        for matcher, errors in (("tracks", tracked), ("sift", blended)):
            ref = pose_from_matches(p0, p1, K, matcher=matcher)
            errors.append((rotation_deg(truth, ref.pose), direction_deg(ref.pose, truth)))
    tracked, blended = np.array(tracked), np.array(blended)
    assert tracked[:, 0].max() < 0.05 and tracked[:, 1].max() < 1.0, tracked.round(2)
    assert blended[:, 1].max() > 10.0  # the scene is one that the other cost gets wrong


def test_isotropy_of_the_grey_levels_closed_form():
    from deepv2cd.eval.tracking import MIN_ISOTROPY, isotropy

    # I = a x^2 + b y^2 about the point: the gradients (2 a x, 2 b y) are uncorrelated over the
    # symmetric window, so the structure tensor's eigenvalues are in the ratio a^2 : b^2
    y, x = np.mgrid[-40:41, -40:41].astype(np.float64)
    centre = np.array([[40.0, 40.0]])
    for a, b in ((1.0, 1.0), (1.0, 0.5), (1.0, 0.25)):
        grey = np.float32(0.02 * (a * x**2 + b * y**2))
        assert isotropy(grey, centre)[0] == pytest.approx((b / a) ** 2, rel=1e-4)
    edge = np.zeros((64, 64), np.uint8)
    edge[:, 32:] = 200
    assert isotropy(edge, np.array([[32.0, 32.0]]))[0] < 1e-6
    # tracks only where the grey levels vary every way: stripes under a faint texture have corners
    # (Shi-Tomasi's) that Lucas-Kanade pins across the stripes and hardly along them; none is kept,
    # and a frame left without corners gives no tracks (not an error)
    import cv2

    rng = np.random.default_rng(3)
    faint = cv2.GaussianBlur(rng.normal(0, 1, (240, 320)), (0, 0), 2.0)
    stripes = np.uint8(np.clip(120 + 80 * np.sin(np.arange(320) / 3.0)[None, :] + 4 * faint / faint.std(), 0, 255))
    moved = np.roll(stripes, (2, 1), axis=(0, 1))
    every, _ = track_corners(stripes, moved, min_isotropy=0.0)
    assert len(every) > 200 and (isotropy(stripes, every) < MIN_ISOTROPY).all()
    assert len(track_corners(stripes, moved)[0]) == 0
    # an even texture loses hardly any
    key, other = _shifted_texture((3.25, -1.5))
    kept, every = track_corners(key, other)[0], track_corners(key, other, min_isotropy=0.0)[0]
    assert len(kept) >= 0.9 * len(every) and (isotropy(key, kept) >= MIN_ISOTROPY).all()


def test_smoothing_both_frames_evens_out_blur_that_differs_between_them():
    import cv2

    # the keyframe blurred along its rows and the other frame along its columns (13 px line kernels,
    # a hand-held camera's blur turns from frame to frame): Lucas-Kanade on the frames as they are
    # loses most tracks and ends 2 px off; on both frames smoothed, fewer are lost and they end closer
    shift = np.array([3.25, -1.5])
    key, other = _shifted_texture(shift)
    along = np.zeros((13, 13), np.float32)
    along[6, :] = 1 / 13
    key, other = cv2.filter2D(key, -1, along), cv2.filter2D(other, -1, along.T.copy())
    errors = {}
    for smoothing in (0.0, 2.0):
        p0, p1 = track_corners(key, other, smoothing=smoothing)
        inside = (p0[:, 0] > 15) & (p0[:, 0] < 305) & (p0[:, 1] > 15) & (p0[:, 1] < 225)
        errors[smoothing] = np.linalg.norm(p1[inside] - p0[inside] - shift, axis=1)
    assert len(errors[2.0]) > 1.5 * len(errors[0.0])
    assert np.median(errors[2.0]) < 0.6 * np.median(errors[0.0])


def test_tracked_pose_takes_the_pass_whose_pose_fits_both_sets_of_tracks(drive_clips):
    from deepv2cd.eval.classical import _essential, selection_cost

    clip = drive_clips[1]
    K = clip.intrinsics.double().numpy()
    passes = [track_corners(clip.images[0], clip.images[2], smoothing=s) for s in (0.0, 2.0)]
    poses = [pose_from_matches(p0, p1, K, matcher="tracks") for p0, p1 in passes]
    union = [np.concatenate([p[k] for p in passes]) for k in (0, 1)]
    assert all(p.reliable for p in poses)  # else the reliable one wins whatever its cost
    costs = [selection_cost(*union, _essential(p.pose), K, 1.0, "tracks") for p in poses]
    chosen = tracked_pose(clip.images[0], clip.images[2], K)
    np.testing.assert_array_equal(chosen.pose, poses[int(np.argmin(costs))].pose)
    np.testing.assert_array_equal(tracked_pose(clip.images[0], clip.images[2], K, smoothing=0).pose, poses[0].pose)
