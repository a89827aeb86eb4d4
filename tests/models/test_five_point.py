"""Five-point poses for predict: triangulation and scale against closed forms, poses on a rendered scene."""

import math
import sys

import numpy as np
import pytest
import torch

pytest.importorskip("cv2", reason="five-point poses need OpenCV (opencv-python-headless)")

from deepv2cd import DeepV2cD  # noqa: E402
from deepv2cd.eval.classical import direction_deg, rotation_deg  # noqa: E402
from deepv2cd.geometry import se3_exp  # noqa: E402
from deepv2cd.models import ModelConfig  # noqa: E402
from deepv2cd.models.five_point import (  # noqa: E402
    MAX_DEPTH_SPREAD,
    Matches,
    depth_agreement,
    five_point_clip,
    five_point_poses,
    keep_consistent,
    metric_scale,
    sampson_error,
    triangulate_keyframe_depth,
)

K = (260.0, 250.0, 161.0, 118.0)  # fx, fy, cx, cy of 320 x 240 frames


def _matrix(k=K):
    return np.array([[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1.0]])


def _project(points, pose, k=K):
    cam = points @ pose[:3, :3].T + pose[:3, 3]
    uv = cam @ _matrix(k).T
    return uv[:, :2] / uv[:, 2:], cam[:, 2]


def _pose(rotvec, t):
    g = se3_exp(torch.tensor([*t, *rotvec], dtype=torch.float64)).numpy()
    return g


def test_triangulated_depth_and_parallax_match_the_scene():
    rng = np.random.default_rng(0)
    points = np.c_[rng.uniform(-2, 2, 50), rng.uniform(-1.5, 1.5, 50), rng.uniform(2, 8, 50)]
    pose = _pose((0.02, -0.05, 0.01), (0.3, -0.05, 0.1))
    p0, z0 = _project(points, np.eye(4))
    p1, _ = _project(points, pose)
    depth, parallax = triangulate_keyframe_depth(p0, p1, pose, K)
    np.testing.assert_allclose(depth, z0, rtol=1e-9)
    # the angle between the two rays at each point: between the camera centres seen from it
    c1 = -pose[:3, :3].T @ pose[:3, 3]
    a, b = points, points - c1
    angle = np.degrees(np.arccos(np.sum(a * b, 1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)))
    np.testing.assert_allclose(parallax, angle, atol=1e-6)


def test_metric_scale_recovers_the_translation_length():
    rng = np.random.default_rng(1)
    pose = _pose((0.01, 0.04, 0.0), (-0.35, 0.02, 0.2))
    unit = pose.copy()
    unit[:3, 3] /= np.linalg.norm(pose[:3, 3])
    # keyframe pixels on the integer grid, each at its own depth
    p0 = np.c_[rng.integers(10, 310, 60), rng.integers(10, 230, 60)].astype(float)
    z = rng.uniform(2.0, 9.0, 60)
    rays = np.c_[p0, np.ones(60)] @ np.linalg.inv(_matrix()).T
    points = rays * z[:, None]
    p1, _ = _project(points, pose)
    depth = np.zeros((240, 320))
    depth[p0[:, 1].astype(int), p0[:, 0].astype(int)] = z
    scale = metric_scale(p0, p1, unit, K, depth)
    assert scale == pytest.approx(np.linalg.norm(pose[:3, 3]), rel=1e-6)
    # a pure rotation has no parallax, so no scale
    turn = _pose((0.0, 0.05, 0.0), (0.0, 0.0, 0.0))
    p1, _ = _project(points, turn)
    still = turn.copy()
    still[0, 3] = 1.0
    assert metric_scale(p0, p1, still, K, depth) is None


def test_depth_agreement_measures_what_no_one_scale_explains():
    rng = np.random.default_rng(2)
    pose = _pose((0.01, 0.04, 0.0), (-0.35, 0.02, 0.2))
    unit = pose.copy()
    unit[:3, 3] /= np.linalg.norm(pose[:3, 3])
    p0 = np.c_[rng.choice(np.arange(10, 310), 60, replace=False), rng.integers(10, 230, 60)].astype(float)
    z = rng.uniform(2.0, 9.0, 60)
    p1, _ = _project((np.c_[p0, np.ones(60)] @ np.linalg.inv(_matrix()).T) * z[:, None], pose)
    at = (p0[:, 1].astype(int), p0[:, 0].astype(int))
    depth = np.zeros((240, 320))
    depth[at] = z
    scale, spread = depth_agreement(p0, p1, unit, K, depth)
    assert scale == pytest.approx(np.linalg.norm(pose[:3, 3]), rel=1e-6) and spread == pytest.approx(0.0, abs=1e-9)
    # the network's depth off by a factor at each point: the spread is the factors' median absolute
    # deviation in log, whatever the scale
    log_factor = rng.normal(0.0, 0.3, 60)
    depth[at] = 3.0 * z * np.exp(log_factor)
    _, spread = depth_agreement(p0, p1, unit, K, depth)
    assert spread == pytest.approx(np.median(np.abs(log_factor - np.median(log_factor))), rel=1e-9)
    # a translation straight down where the camera moved sideways triangulates depths that no one
    # scale maps onto the true ones
    depth[at] = z
    wrong = unit.copy()
    wrong[:3, 3] = [0.0, 1.0, 0.0]
    assert depth_agreement(p0, p1, wrong, K, depth)[1] > MAX_DEPTH_SPREAD


def _texture(rng, size=512):
    """Blobs and edges at several scales, the structure SIFT keys on."""
    tex = np.zeros((size, size))
    for cells in (8, 16, 32, 64, 128):
        coarse = rng.uniform(0, 1, (cells, cells))
        tex += np.kron(coarse, np.ones((size // cells, size // cells))) / cells ** 0.3
    return 255 * (tex - tex.min()) / (tex.max() - tex.min())


PLANES = (  # (normal n, offset d: n.x = d, in-plane axes u, v) of a room seen from near its centre
    ((0, 0, 1.0), 7.0, (1, 0, 0), (0, 1, 0)),    # back wall
    ((0, 1.0, 0), 1.4, (1, 0, 0), (0, 0, 1)),    # floor
    ((1.0, 0, 0), -2.5, (0, 0, 1), (0, 1, 0)),   # left wall
    ((1.0, 0, 0), 2.5, (0, 0, 1), (0, 1, 0)),    # right wall
    ((0, 1.0, 0), -1.6, (1, 0, 0), (0, 0, 1)),   # ceiling
)


def render(pose, textures, k=K, size=(240, 320), texels_per_m=30.0):
    """Image and depth of the room of :data:`PLANES` seen by the camera ``pose`` (world to camera)."""
    H, W = size
    v, u = np.mgrid[0:H, 0:W].astype(float)
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(_matrix(k)).T  # z = 1: s below is the depth
    R, t = pose[:3, :3], pose[:3, 3]
    centre = -R.T @ t
    dirs = rays @ R  # world directions (R^T ray) for each pixel
    best = np.full((H, W), np.inf)
    image = np.zeros((H, W))
    for (n, d, a, b), tex in zip(PLANES, textures):
        n, a, b = map(np.asarray, (n, a, b))
        denom = dirs @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (d - centre @ n) / denom
        hit = (s > 0) & (s < best)
        x = centre + np.where(hit, s, 0.0)[..., None] * dirs
        tu = np.mod((x[hit] @ a) * texels_per_m, tex.shape[1] - 2)  # sampled bilinearly
        tv = np.mod((x[hit] @ b) * texels_per_m, tex.shape[0] - 2)
        iu, iv = tu.astype(int), tv.astype(int)
        fu, fv = tu - iu, tv - iv
        image[hit] = ((1 - fv) * ((1 - fu) * tex[iv, iu] + fu * tex[iv, iu + 1])
                      + fv * ((1 - fu) * tex[iv + 1, iu] + fu * tex[iv + 1, iu + 1]))
        best[hit] = s[hit]
    return image, best


@pytest.fixture(scope="module")
def room_pair():
    rng = np.random.default_rng(3)
    textures = [_texture(rng) for _ in PLANES]
    truth = _pose((0.03, -0.12, 0.02), (0.45, 0.05, -0.2))  # a wide two-view baseline, 7 degrees of turn
    key, depth = render(np.eye(4), textures)
    other, _ = render(truth, textures)
    images = torch.from_numpy(np.stack([key, other])).float()[:, None].expand(2, 3, 240, 320).contiguous()
    return images, torch.from_numpy(depth).float(), truth


@pytest.fixture(scope="module")
def hand_held_step():
    """Grey frames and keyframe depth of a hand-held step in the room: 1.8 degrees of turn, 7 cm."""
    rng = np.random.default_rng(3)
    textures = [_texture(rng) for _ in PLANES]
    truth = _pose((0.01, -0.03, 0.005), (0.06, 0.01, -0.03))
    (key, depth), (other, _) = render(np.eye(4), textures), render(truth, textures)
    return key, other, depth, truth


def _as_clip(frames) -> torch.Tensor:
    return torch.from_numpy(np.stack(frames)).float()[:, None].expand(len(frames), 3, 240, 320).contiguous()


def test_five_point_poses_recover_a_rendered_wide_baseline(room_pair):
    images, depth, truth = room_pair
    network = torch.eye(4).repeat(2, 1, 1)  # a network that saw no motion at all
    poses, rows = five_point_poses(images, torch.tensor(K), depth, network)
    assert rows[0]["used"] and rows[0]["inliers"] >= 100
    g = poses[1].double().numpy()
    assert rotation_deg(g, truth) < 0.3
    assert direction_deg(g, truth) < 3.0
    # metric through the depth given: the true depth gives the true length
    assert np.linalg.norm(g[:3, 3]) == pytest.approx(np.linalg.norm(truth[:3, 3]), rel=0.05)
    assert torch.equal(poses[0], torch.eye(4))


def test_blurred_frames_take_the_pose_of_tracked_corners(hand_held_step):
    import cv2

    from deepv2cd.eval.classical import five_point_pose

    # a hand-held step through a blurred lens: SIFT keeps too few matches
    key, other, depth, truth = hand_held_step
    images = _as_clip([cv2.GaussianBlur(x, (0, 0), 3.5) for x in (key, other)])
    assert not five_point_pose(images[0], images[1], K).reliable
    still = torch.eye(4).repeat(2, 1, 1)
    poses, rows = five_point_poses(images, torch.tensor(K), torch.from_numpy(depth).float(), still)
    assert rows[0]["used"] and rows[0]["matcher"] == "tracks" and rows[0]["translation"]
    g = poses[1].double().numpy()
    assert rotation_deg(g, truth) < 0.2  # SIFT's pose here: 0.46 degrees and 52 off in direction
    assert direction_deg(g, truth) < 8.0
    assert np.linalg.norm(g[:3, 3]) == pytest.approx(np.linalg.norm(truth[:3, 3]), rel=0.1)
    # frames below MIN_TRACKING_PIXELS keep the network's pose: tracks are too coarse there
    small = torch.nn.functional.avg_pool2d(images, 2)
    half = torch.tensor(K) / 2 - torch.tensor([0.0, 0.0, 0.25, 0.25])
    _, rows = five_point_poses(small, half, torch.ones(120, 160), still)
    assert not rows[0]["used"] and rows[0]["matcher"] == "sift"


def test_unreliable_pairs_keep_the_network_poses():
    flat = torch.full((3, 3, 120, 160), 128.0)
    network = torch.eye(4).repeat(3, 1, 1)
    network[1, 0, 3], network[2, 2, 3] = 0.2, -0.4
    poses, rows = five_point_poses(flat, torch.tensor([100.0, 100.0, 80.0, 60.0]), torch.ones(120, 160), network)
    assert [r["used"] for r in rows] == [False, False]
    assert torch.equal(poses, network)
    with pytest.raises(ValueError, match="depth"):
        five_point_poses(flat, torch.tensor([100.0, 100.0, 80.0, 60.0]), torch.ones(60, 80), network)


def test_clip_helper_works_in_the_networks_unit(room_pair):
    images, depth, truth = room_pair
    poses, rows = five_point_clip(images[None], torch.tensor([K]), depth[None] * 10.0,
                                  torch.eye(4).repeat(1, 2, 1, 1), depth_scale=10.0)
    assert rows[0][0]["used"]
    # in the networks' unit (metres x 10): ten times the true length
    assert float(poses[0, 1, :3, 3].norm()) == pytest.approx(10 * np.linalg.norm(truth[:3, 3]), rel=0.05)


def test_predict_takes_the_five_point_pose(room_pair):
    images, _, truth = room_pair
    torch.manual_seed(0)
    model = DeepV2cD(ModelConfig.preset("cpu-indoor")).eval()  # random weights: its own poses are noise
    pred = model.predict(images, K, iterations=1, refine_poses=False)
    assert pred.five_point is not None and pred.five_point[0][0]["used"] and pred.five_point[0][0]["frame"] == 1
    g = pred.poses[0].double().numpy()
    rel = g[1] @ np.linalg.inv(g[0])
    assert rotation_deg(rel, truth) < 0.3 and direction_deg(rel, truth) < 3.0
    # keyframe last: the rows name frames in the caller's order
    flipped = model.predict(images.flip(0), K, iterations=1, keyframe=1, refine_poses=False)
    assert flipped.five_point[0][0]["frame"] == 0
    network = model.predict(images, K, iterations=1, refine_poses=False, pose_source="network")
    assert network.five_point is None
    assert rotation_deg(network.poses[0, 1].double().numpy(), truth) > 1.0  # what the fallback would give
    with pytest.raises(ValueError, match="pose_source"):
        model.predict(images, K, iterations=1, pose_source="sift")


def test_missing_opencv_names_the_way_out(monkeypatch, room_pair):
    images, depth, _ = room_pair
    monkeypatch.setitem(sys.modules, "cv2", None)
    with pytest.raises(ImportError, match="pose_source='network'"):
        five_point_clip(images[None], torch.tensor([K]), depth[None], torch.eye(4).repeat(1, 2, 1, 1))


def test_parallax_example_in_the_docstring_is_the_closed_form():
    # the doctest's pair: 1 m sideways, a point 2 m ahead: rays meet at atan(1 / 2)
    z, a = triangulate_keyframe_depth(np.array([[60.0, 50.0]]), np.array([[10.0, 50.0]]),
                                      np.array([[1, 0, 0, -1.0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
                                      (100.0, 100.0, 60.0, 50.0))
    assert z[0] == pytest.approx(2.0) and a[0] == pytest.approx(math.degrees(math.atan(0.5)))


def test_sampson_error_of_a_rectified_pair_is_half_the_vertical_offset_over_root_two():
    # a sideways baseline: the epipolar lines are the image rows, so a match dv rows off lies
    # dv / sqrt(2) from the nearest exact pair (both points move by dv / 2)
    pose = np.eye(4)
    pose[0, 3] = -0.3
    p0 = np.array([[100.0, 80.0], [50.0, 120.0], [200.0, 30.0]])
    p1 = p0 + np.array([[-12.0, 0.0], [-30.0, 1.5], [-5.0, -4.0]])
    np.testing.assert_allclose(sampson_error(p0, p1, pose, K), [0.0, 1.5 / math.sqrt(2), 4.0 / math.sqrt(2)],
                               atol=1e-9)
    assert np.isnan(sampson_error(p0, p1, np.eye(4), K)).all()  # no baseline, no epipolar geometry


def test_refined_poses_that_leave_the_matches_revert_to_the_five_point_pose():
    rng = np.random.default_rng(2)
    truth = _pose((0.01, 0.05, 0.0), (0.4, 0.0, 0.1))
    points = np.c_[rng.uniform(-2, 2, 80), rng.uniform(-1, 1, 80), rng.uniform(3, 8, 80)]
    p0, _ = _project(points, np.eye(4))
    p1, _ = _project(points, truth)
    matches = Matches(p0, p1, np.array(K), 0.0)
    start = torch.eye(4, dtype=torch.float64).repeat(1, 3, 1, 1)
    start[0, 1] = start[0, 2] = torch.from_numpy(truth)
    refined = start.clone()
    refined[0, 2] = torch.from_numpy(_pose((0.01 + math.radians(3), 0.05, 0.0), (0.4, 0.0, 0.1)))  # tilted 3 deg
    refined[0, 1, :3, 3] *= 2.0  # the same geometry, another length: consistent
    rows = [[{"frame": 1, "used": True, "matches": matches}, {"frame": 2, "used": True, "matches": matches},
             {"frame": 0, "used": False}]]
    out = keep_consistent(refined, start, rows)
    assert [r["refined"] for r in rows[0]] == [True, False, None]
    assert torch.equal(out[0, 1], refined[0, 1]) and torch.equal(out[0, 2], start[0, 2])


def test_a_camera_that_hardly_moves_keeps_the_network_translation_or_pose():
    """A 1 cm step: the inliers move by under a pixel, nearly all of it the rotation's, so the
    translation's direction is ill-conditioned (90 degrees off here) while the rotation holds: the
    pose takes the five-point rotation and the network's translation. A 2 mm step (0.3 px): the
    frames are as good as the same, and the network's pose stays whole."""
    from deepv2cd.models import five_point
    from deepv2cd.models.five_point import translation_flow

    rng = np.random.default_rng(3)
    textures = [_texture(rng) for _ in PLANES]
    key, depth = render(np.eye(4), textures)
    network = torch.eye(4).repeat(2, 1, 1)
    network[1, :3, 3] = torch.tensor([0.004, 0.001, 0.002])
    for step, used in ((0.01, True), (0.002, False)):
        truth = _pose((0.0, 0.0005, 0.0), (step, 0.0, 0.0))
        other, _ = render(truth, textures)
        images = torch.from_numpy(np.stack([key, other])).float()[:, None].expand(2, 3, 240, 320).contiguous()
        poses, rows = five_point_poses(images, torch.tensor(K), torch.from_numpy(depth).float(), network)
        row = rows[0]
        # once the rotation is out (the five-point one, or a turn on the spot fitted) under half a pixel
        left = min(row["translation_flow_px"], math.inf if row["turn_px"] is None else row["turn_px"])
        assert row["inliers"] >= 100 and left < five_point.MIN_TRANSLATION_FLOW_PX + 0.005, row  # rows round
        assert row["used"] is used and not row["translation"], row
        if used:
            assert row["flow_px"] >= five_point.MIN_FLOW_PX
            assert rotation_deg(truth, poses[1].double().numpy()) < 0.2  # the network's is off by 0.03
            assert not torch.equal(poses[1, :3, :3], network[1, :3, :3])
            # the network's direction, no longer than the network's nor than the inliers show
            t, t_net = poses[1, :3, 3].double(), network[1, :3, 3].double()
            assert torch.allclose(t / t.norm(), t_net / t_net.norm()) and t.norm() <= t_net.norm() + 1e-9
            m = row["matches"]
            assert m.depth is not None and len(m.depth) == len(m.points0)
            shown = translation_flow(m.points0, poses[1].double().numpy(), K, m.depth)
            assert shown <= row["translation_flow_px"] + 0.01
        else:
            assert row["flow_px"] < five_point.MIN_FLOW_PX and torch.equal(poses, network) and "matches" not in row


def _posed_pair(seed: int, truth: np.ndarray, network_pose: np.ndarray):
    """:func:`five_point_poses` of the textured planes seen from the identity and from ``truth``, the
    motion network saying ``network_pose``: ``(poses, rows, images, depth, network poses)``."""
    rng = np.random.default_rng(seed)
    textures = [_texture(rng) for _ in PLANES]
    key, depth = render(np.eye(4), textures)
    other, _ = render(truth, textures)
    network = torch.eye(4, dtype=torch.float64).repeat(2, 1, 1)
    network[1] = torch.from_numpy(network_pose)
    images = torch.from_numpy(np.stack([key, other])).float()[:, None].expand(2, 3, 240, 320).contiguous()
    poses, rows = five_point_poses(images, torch.tensor(K), torch.from_numpy(depth).float(), network)
    return poses, rows, images, depth, network


def test_a_still_camera_takes_no_more_translation_than_its_inliers_show_and_holds_its_rotation():
    """A camera held still (a 2 mm step and a small turn) whose network pose says it stepped 5 cm:
    the five-point rotation comes with that direction shortened until it moves the inliers, through
    the depth, no more than they move once the rotation is out. A refinement that then trades
    rotation for translation (0.5 degrees for 4 cm) reprojects the inliers pixels off and reverts;
    one that stays near the truth keeps its translation, with the matches' rotation."""
    from deepv2cd.models.five_point import ROTATION_ONLY_SLACK_PX, reprojection_error, translation_flow

    truth = _pose((0.0, 0.005, 0.0), (0.002, 0.0, 0.0))
    poses, rows, _, depth, network = _posed_pair(3, truth, _pose((0.0, 0.012, 0.0), (0.05, 0.0, 0.0)))
    row = rows[0]
    assert row["used"] and not row["translation"], row
    g = poses[1].numpy()
    assert rotation_deg(truth, g) < 0.05
    # a pure rotation fits the inliers to under half a pixel too, by taking the step's parallax for a
    # turn (0.04 degrees off): the five-point rotation reprojects them the closer and stays (0.01)
    assert row["turn_px"] < 0.5 and rotation_deg(truth, g) < 0.02
    direction = g[:3, 3] / np.linalg.norm(g[:3, 3])
    assert np.allclose(direction, network[1, :3, 3].numpy() / 0.05)  # the network's direction ...
    m = row["matches"]
    shown = translation_flow(m.points0, g, K, m.depth)
    assert shown == pytest.approx(row["translation_flow_px"], abs=0.01)  # ... as long as the inliers show
    assert np.linalg.norm(g[:3, 3]) < 0.01
    # the depth carried is the network's (here the true one) at the inliers
    x, y = np.rint(m.points0).astype(int).T
    np.testing.assert_allclose(m.depth, depth[y, x])

    start = poses[None].clone()
    drifted = _pose((0.0, 0.005 + math.radians(0.5), 0.0), (-0.04, 0.0, 0.0))  # the turn traded for a step
    near = _pose((0.0, 0.0051, 0.0), (0.003, 0.0, 0.0))
    for refined_pose, kept in ((drifted, False), (near, True)):
        refined = start.clone()
        refined[0, 1] = torch.from_numpy(refined_pose) * torch.tensor([1.0, 1, 1, 100.0]).double()  # in cm
        refined[0, 1, 3, 3] = 1.0
        out = keep_consistent(refined, start * torch.tensor([1.0, 1, 1, 100.0]).double(), [rows], depth_scale=100.0)
        error = float(np.median(reprojection_error(m.points0, m.points1, refined_pose, K, m.depth)))
        assert (error <= 1.25 * m.median_px + ROTATION_ONLY_SLACK_PX) is kept and row["refined"] is kept, error
        expected = refined[0, 1].clone() if kept else start[0, 1] * torch.tensor([1.0, 1, 1, 100.0])
        expected[:3, :3] = start[0, 1, :3, :3]  # kept or not, a turn on the spot keeps the matches' rotation
        assert torch.equal(out[0, 1], expected)


def test_reprojection_error_and_translation_flow_closed_form():
    from deepv2cd.models.five_point import reprojection_error, translation_flow

    g = _pose((0.0, 0.0, 0.0), (-0.5, 0.0, 0.0))  # half a metre to the right: x moves by fx * 0.5 / z
    p0 = np.array([[161.0, 118.0], [200.0, 100.0]])
    z = np.array([2.0, 5.0])
    shift = K[0] * 0.5 / z
    p1 = p0 - np.c_[shift, np.zeros(2)] + np.array([[0.0, 3.0], [4.0, 0.0]])
    np.testing.assert_allclose(reprojection_error(p0, p1, g, K, z), [3.0, 4.0], atol=1e-9)
    assert translation_flow(p0, g, K, z) == pytest.approx(np.median(shift))
    turn = _pose((0.0, 0.1, 0.0), (0.0, 0.0, 0.0))
    assert translation_flow(p0, turn, K, z) == pytest.approx(0.0, abs=1e-12)
    behind = _pose((0.0, 0.0, 0.0), (0.0, 0.0, -10.0))
    assert np.isinf(reprojection_error(p0, p1, behind, K, z)).all() and translation_flow(p0, behind, K, z) == 0.0


def test_inlier_flow_takes_the_rotation_out():
    from deepv2cd.eval.classical import FivePointPose
    from deepv2cd.models.five_point import inlier_flow

    rng = np.random.default_rng(4)
    points = np.c_[rng.uniform(-2, 2, 40), rng.uniform(-1, 1, 40), rng.uniform(3, 8, 40)]
    turn = _pose((0.0, 0.08, 0.0), (0.0, 0.0, 0.0))  # a pure turn: no translation flow at all
    p0, _ = _project(points, np.eye(4))
    p1, _ = _project(points, turn)
    observed, moved = inlier_flow(FivePointPose(turn, 40, 40, p0, p1), K)
    assert observed == pytest.approx(np.median(np.linalg.norm(p1 - p0, axis=1))) and observed > 15.0
    assert moved == pytest.approx(0.0, abs=1e-9)


def test_a_turn_that_explains_a_small_motion_is_not_used(monkeypatch):
    # the degenerate solution of a camera that hardly moves: the points move by 3 pixels, the pose
    # turns by 3 degrees and translates to cancel it (well supported by inliers all the same)
    from deepv2cd.eval.classical import FivePointPose
    from deepv2cd.models import five_point

    rng = np.random.default_rng(5)
    p0 = np.c_[rng.uniform(20, 300, 300), rng.uniform(20, 220, 300)]
    p1 = p0 + [2.7, 1.3]
    wrong = _pose((0.0, math.radians(3), 0.0), (0.0, 0.0, 0.0))
    wrong[:3, 3] = [1.0, 0.0, 0.0]
    monkeypatch.setattr(five_point, "five_point_pose", lambda *a, **k: FivePointPose(wrong, 320, 300, p0, p1))
    network = torch.eye(4).repeat(2, 1, 1)
    poses, rows = five_point.five_point_poses(torch.zeros(2, 3, 240, 320), torch.tensor(K), torch.ones(240, 320),
                                              network)
    assert rows[0]["flow_px"] > five_point.MIN_FLOW_PX  # moves enough: the rotation check rejects it
    assert rows[0]["translation_flow_px"] > five_point.MAX_FLOW_GAIN * rows[0]["flow_px"] + five_point.FLOW_SLACK_PX
    assert not rows[0]["used"] and torch.equal(poses, network)


def test_a_degenerate_sift_pose_gives_way_to_the_tracked_corners(monkeypatch, hand_held_step):
    from deepv2cd.eval.classical import FivePointPose
    from deepv2cd.models import five_point

    key, other, depth, truth = hand_held_step
    images = _as_clip([key, other])
    # SIFT's pose: a 12-degree turn cancelled by a translation, well supported all the same
    sift = five_point.five_point_pose(images[0], images[1], K)
    wrong = _pose((0.0, math.radians(12), 0.0), (0.0, 0.0, 0.0))
    wrong[:3, 3] = [1.0, 0.0, 0.0]
    degenerate = FivePointPose(wrong, 320, 300, sift.points0[:300], sift.points1[:300])
    assert not five_point.usable(degenerate, *five_point.inlier_flow(degenerate, K))
    monkeypatch.setattr(five_point, "five_point_pose", lambda *a, **k: degenerate)
    poses, rows = five_point.five_point_poses(images, torch.tensor(K), torch.from_numpy(depth).float(),
                                              torch.eye(4).repeat(2, 1, 1))
    assert rows[0]["used"] and rows[0]["matcher"] == "tracks"
    g = poses[1].double().numpy()
    assert rotation_deg(g, truth) < 0.2 and direction_deg(g, truth) < 8.0


def test_a_sift_pose_whose_depths_disagree_gives_way_to_the_tracked_corners(monkeypatch, hand_held_step):
    from deepv2cd.eval.classical import FivePointPose
    from deepv2cd.models import five_point

    key, other, depth, truth = hand_held_step
    images = _as_clip([key, other])
    sift = five_point.five_point_pose(images[0], images[1], K)
    # the true turn with the translation pointing up and forward where the camera moved sideways
    wrong = truth.copy()
    wrong[:3, 3] = [0.0, -0.5**0.5, 0.5**0.5]
    bad = FivePointPose(wrong, sift.matches, sift.inliers, sift.points0, sift.points1)
    assert five_point.usable(bad, *five_point.inlier_flow(bad, K))
    assert five_point.depth_agreement(bad.points0, bad.points1, wrong, K, depth)[1] > MAX_DEPTH_SPREAD
    monkeypatch.setattr(five_point, "five_point_pose", lambda *a, **k: bad)
    poses, rows = five_point.five_point_poses(images, torch.tensor(K), torch.from_numpy(depth).float(),
                                              torch.eye(4).repeat(2, 1, 1))
    assert rows[0]["used"] and rows[0]["matcher"] == "tracks" and rows[0]["depth_spread"] < MAX_DEPTH_SPREAD
    g = poses[1].double().numpy()
    assert direction_deg(g, truth) < 8.0
    assert np.linalg.norm(g[:3, 3]) == pytest.approx(np.linalg.norm(truth[:3, 3]), rel=0.1)


def test_predict_command_matches_the_frames_read_again(tmp_path, room_pair):
    # the command reads the frames at the network's size for the maps and once more at their own
    # size for the five-point matching; the trajectory then holds the five-point pose
    import json

    from PIL import Image

    from deepv2cd.cli import main
    from deepv2cd.io import read_poses_kitti

    images, _, truth = room_pair
    folder = tmp_path / "pair"
    folder.mkdir()
    for i, frame in enumerate(images):
        Image.fromarray(frame.permute(1, 2, 0).round().clamp(0, 255).byte().numpy()).save(folder / f"{i}.png")
    (folder / "intrinsics.txt").write_text(" ".join(str(v) for v in K))
    torch.manual_seed(0)
    config = ModelConfig.preset("cpu-indoor").replace(iterations=1, photometric_refinement=False)
    DeepV2cD(config).save(tmp_path / "tiny")
    out = tmp_path / "out"
    assert main(["predict", "--checkpoint", str(tmp_path / "tiny"), "--input", str(folder), "--out", str(out),
                 "--no-progress", "--device", "cpu"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["input"]["size"] == [96, 128] and summary["options"]["match_size"] == [240, 320]
    assert summary["keyframes"][0]["stats"]["five_point_frames"] == 1  # SIFT matches the sharp room pair
    assert summary["keyframes"][0]["stats"]["tracked_frames"] == 0
    g = read_poses_kitti(out / "trajectory_kitti.txt").numpy()  # world-to-camera, the first frame the world
    rel = g[1] @ np.linalg.inv(g[0])
    assert rotation_deg(rel, truth) < 0.3 and direction_deg(rel, truth) < 3.0


def test_inliers_far_away_count_in_front_of_the_cameras():
    # a 4 cm step seen through a long lens: the walls lie 70-180 baselines away, where OpenCV's
    # cheirality check drops points beyond 50 by default; the good matches must still count
    from deepv2cd.eval.classical import five_point_pose

    rng = np.random.default_rng(6)
    textures = [_texture(rng) for _ in PLANES]
    lens = (700.0, 700.0, 159.5, 119.5)
    step = _pose((0.0, 0.002, 0.0), (0.04, 0.0, 0.0))
    key, _ = render(np.eye(4), textures, k=lens, texels_per_m=120.0)
    other, _ = render(step, textures, k=lens, texels_per_m=120.0)
    ref = five_point_pose(key, other, lens)
    # (OpenCV's default keeps 5 of the 1072 matches here; RANSAC's 1-pixel threshold about half
    # of them at 4 pixels of motion)
    assert ref.matches >= 150 and ref.inliers >= max(100, 0.4 * ref.matches)


def test_a_turn_on_the_spot_takes_the_pure_rotation_where_it_fits_the_matches_the_better():
    """A camera turning on the spot leaves the five-point solver a translation to spend on the noise;
    the pure rotation fitted to the same inliers moves them onto their matches more closely through
    the depth, and it is the pose's rotation. The 2 mm step above, whose parallax the fit would take
    for a turn, keeps the five-point rotation (that test)."""
    from deepv2cd.eval.classical import five_point_pose, sift_features
    from deepv2cd.eval.rotation import rotation_between

    truth = _pose((0.004, -0.006, 0.002), (0.0, 0.0, 0.0))
    poses, rows, images, _, _ = _posed_pair(5, truth, _pose((0.0, 0.01, 0.0), (0.03, 0.0, 0.01)))
    row = rows[0]
    assert row["used"] and not row["translation"] and row["turn_px"] < 0.5, row
    five_point = five_point_pose(sift_features(images[0]), images[1], K)
    assert five_point.reliable
    turned = rotation_deg(truth, poses[1].numpy())
    assert turned < 0.01 and turned < 0.75 * rotation_deg(truth, five_point.pose)  # 0.006 against 0.011
    m = row["matches"]
    np.testing.assert_allclose(poses[1, :3, :3].numpy(), rotation_between(m.points0, m.points1, K)[0], atol=1e-9)


def _matched(pose, points, noise: float, seed: int, matcher: str, fitted=None):
    """A FivePointPose of ``points`` seen from the identity and from ``pose``, pixels off by ``noise``
    px, carrying ``fitted`` (default ``pose``) as its pose."""
    from deepv2cd.eval.classical import FivePointPose

    rng = np.random.default_rng(seed)
    p0, _ = _project(points, np.eye(4))
    p1, _ = _project(points, pose)
    p0, p1 = p0 + rng.normal(0, noise, p0.shape), p1 + rng.normal(0, noise, p1.shape)
    g = (pose if fitted is None else fitted).copy()
    g[:3, 3] /= np.linalg.norm(g[:3, 3])
    return FivePointPose(g, len(p0), len(p0), p0, p1, matcher=matcher)


def test_a_sift_pose_that_misfits_precise_tracks_gives_way_to_theirs():
    from deepv2cd.models.five_point import MAX_MISFIT, misfit, prefers_tracks

    rng = np.random.default_rng(7)
    points = np.c_[rng.uniform(-2, 2, 400), rng.uniform(-1.5, 1.5, 400), rng.uniform(2, 8, 400)]
    truth = _pose((0.01, 0.03, 0.0), (0.08, 0.0, 0.02))
    tracks = _matched(truth, points, 0.05, 1, "tracks")
    # SIFT keypoints a few tenths of a pixel off, and a pose bent 0.3 degrees towards something moving
    bent = _pose((0.01 + math.radians(0.3), 0.03, 0.0), (0.08, 0.0, 0.02))
    sift = _matched(truth, points[:150], 0.3, 2, "sift", fitted=bent)
    assert misfit(sift.pose, tracks, K) > MAX_MISFIT
    assert prefers_tracks(tracks, sift, K)
    # ... unless the tracked pose misfits the SIFT matches by more still
    assert not prefers_tracks(_matched(truth, points, 0.05, 1, "tracks", fitted=_pose((0.05, 0.03, 0.0),
                                                                                    (0.08, 0.0, 0.02))), sift, K)
    # both right: each fits the other's matches about as well as its own, and SIFT's stays
    fair = _matched(truth, points[:150], 0.3, 2, "sift")
    assert misfit(fair.pose, tracks, K) < MAX_MISFIT and not prefers_tracks(tracks, fair, K)
