"""SynthDrive: determinism, the Clip contract, geometric truth of the renders, the simulated lidar."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from deepv2cd.data import SynthDrive, collate
from deepv2cd.data.synthdrive import SPLITS, TEST_CLIPS, TEST_SEED, render_clip
from deepv2cd.data.synthdrive.noise import band, fbm2, pulse
from deepv2cd.data.synthdrive.render import intrinsics_for, render_frame
from deepv2cd.data.synthdrive.scene import BUILDING, camera_pose
from deepv2cd.data.synthdrive.scene_sampling import sample_scene
from deepv2cd.geometry import relative_pose, warp

SIZE = (64, 192)


@pytest.fixture(scope="module")
def rendered():
    ds = SynthDrive(8, frames=5, size=SIZE, seed=11)
    return [ds.render(i) for i in range(8)]


def test_same_seed_and_index_give_identical_clips():
    a = SynthDrive(3, frames=3, size=(32, 96), seed=7)[2]
    b = SynthDrive(3, frames=3, size=(32, 96), seed=7)[2]
    for name in ("images", "poses", "intrinsics", "depth", "depth_dense", "dynamic"):
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    c = SynthDrive(3, frames=3, size=(32, 96), seed=8)[2]
    assert not torch.equal(a.images, c.images)
    assert not torch.equal(a.poses, c.poses)
    d = SynthDrive(3, frames=3, size=(32, 96), seed=7)[1]
    assert not torch.equal(a.images, d.images)


def test_clip_contract_keyframe_first_and_metadata():
    ds = SynthDrive(2, frames=5, size=(32, 96), seed=3, gt="dense")
    clip = ds[1]
    assert clip.images.shape == (5, 3, 32, 96) and clip.images.dtype == torch.float32
    assert 0 <= clip.images.min() and clip.images.max() <= 255
    assert clip.meta["frame_ids"] == [2, 0, 1, 3, 4]
    assert {"dataset", "seed", "index", "gt"} <= set(clip.meta)
    assert clip.meta["dataset"] == "synthdrive" and clip.meta["seed"] == 3 and clip.meta["index"] == 1
    assert torch.equal(clip.depth, clip.depth_dense)
    assert clip.dynamic.dtype == torch.bool
    # Keyframe camera above y = 0, the others before and after it along the road (forward motion).
    centres = [(-p[:3, :3].T @ p[:3, 3]).numpy() for p in clip.poses.double()]
    forward = [c[1] for c in centres]
    assert abs(forward[0]) < 1e-5 and forward[1] < forward[2] < 0 < forward[3] < forward[4]
    steps = np.diff(sorted(forward))
    assert np.all((steps > 0.4) & (steps < 1.7)), steps
    lidar = SynthDrive(2, frames=5, size=(32, 96), seed=3, gt="lidar")[1]
    assert torch.equal(lidar.depth_dense, clip.depth_dense)
    assert 0 < (lidar.depth > 0).sum() < (clip.depth > 0).sum()
    batch = collate([clip, ds[0]])
    assert batch.images.shape == (2, 5, 3, 32, 96)


def test_bad_arguments_are_one_line_errors():
    with pytest.raises(ValueError, match="gt"):
        SynthDrive(2, gt="sparse")
    with pytest.raises(ValueError, match="frames"):
        SynthDrive(2, frames=1)
    with pytest.raises(ValueError, match="size"):
        SynthDrive(2, size=(4, 4))
    with pytest.raises(ValueError, match="split"):
        SynthDrive.split("training")
    with pytest.raises(IndexError):
        SynthDrive(2, size=(32, 96))[2]


def test_splits_are_fixed_and_disjoint():
    test = SynthDrive.split("test", frames=3, size=(32, 96))
    assert len(test) == TEST_CLIPS == 64 and test.seed == TEST_SEED
    seeds = [seed for seed, _ in SPLITS.values()]
    assert len(set(seeds)) == 3
    assert len(SynthDrive.split("train", size=(32, 96))) >= 10000 and len(SynthDrive.split("val")) == 16
    firsts = [SynthDrive.split(name, frames=3, size=(32, 96))[0].images for name in SPLITS]
    assert not torch.equal(firsts[0], firsts[1]) and not torch.equal(firsts[1], firsts[2])


def test_ground_depth_matches_the_closed_form():
    """An empty street seen by a level camera: z-depth of the ground at row v is f h / (v - cy)."""
    scene = sample_scene(np.random.default_rng(0), frames=3)
    empty = replace(scene, kind=scene.kind[:0], material=scene.material[:0], center=scene.center[:0],
                    half=scene.half[:0], yaw=scene.yaw[:0], velocity=scene.velocity[:0], track=scene.track[:0],
                    params=scene.params[:0], tracks=[])
    h, w = 40, 120
    K = intrinsics_for((h, w), 81.0)
    pose = camera_pose((0.5, 0.0, 1.65), 0.0, 0.0, 0.0)
    depth = render_frame(empty, pose, 0.0, K, (h, w))["depth"]
    rows = np.arange(h)
    below = rows > K[3]
    expected = K[1] * 1.65 / (rows[below] - K[3])
    np.testing.assert_allclose(depth[below], np.broadcast_to(expected[:, None], (below.sum(), w)), rtol=1e-5)
    assert np.all(depth[~below] == 0)  # sky above the horizon


def test_box_depth_and_extent_match_the_closed_form():
    """One building face 20 m ahead: depth 20 m wherever its projected rectangle covers a pixel."""
    scene = sample_scene(np.random.default_rng(1), frames=3)
    one = replace(scene, kind=np.array([0]), material=np.array([BUILDING]),
                  center=np.array([[0.0, 25.0, 3.0]]), half=np.array([[4.0, 5.0, 3.0]]), yaw=np.array([0.0]),
                  velocity=np.zeros((1, 3)), track=np.array([-1]), params=scene.params[:1] * 0 + 0.5, tracks=[])
    h, w = 48, 160
    K = intrinsics_for((h, w), 81.0)
    pose = camera_pose((0.0, 0.0, 1.65), 0.0, 0.0, 0.0)
    fr = render_frame(one, pose, 0.0, K, (h, w))
    u = np.arange(w)
    v = np.arange(h)
    x = (u - K[2]) / K[0] * 20.0
    z_up = 1.65 - (v - K[3]) / K[1] * 20.0
    inside = (np.abs(x)[None, :] < 4.0 - 1e-3) & ((z_up > 1e-3) & (z_up < 6.0 - 1e-3))[:, None]
    assert inside.sum() > 100
    np.testing.assert_allclose(fr["depth"][inside], 20.0, rtol=1e-5)
    assert not np.any(np.isclose(fr["depth"][~inside], 20.0, rtol=1e-4) & (fr["ids"][~inside] == 0))


def test_warping_with_true_depth_and_poses_explains_static_pixels(rendered, visible_in):
    """Photometric L1 after the ground-truth warp is <= 1/3 of the identity warp's on static pixels,
    and measurably worse on moving cars (so the moving mask is right)."""
    static_gt, static_id, moving_gt = [], [], []
    for r in rendered:
        k = r.key
        key_img = torch.from_numpy(r.images[k]).permute(2, 0, 1)
        K = torch.from_numpy(r.intrinsics).float()[None]
        depth = torch.from_numpy(r.depth[k])[None]
        dyn = torch.from_numpy(r.dynamic[k])
        for j in range(r.num_frames):
            if j == k:
                continue
            seen, T = visible_in(r, j)
            img_j = torch.from_numpy(r.images[j]).permute(2, 0, 1)[None]
            warped, valid = warp(img_j, depth, T, K)
            err = (warped[0] - key_img).abs().mean(0)
            ident = (img_j[0] - key_img).abs().mean(0)
            static = seen & valid[0] & ~dyn
            static_gt.append(err[static])
            static_id.append(ident[static])
            moving = valid[0] & dyn
            moving_gt.append(err[moving])
    l1_gt = torch.cat(static_gt).mean()
    l1_id = torch.cat(static_id).mean()
    l1_moving = torch.cat(moving_gt).mean()
    assert torch.cat(moving_gt).numel() > 200
    assert l1_gt <= l1_id / 3, (l1_gt, l1_id)
    assert l1_moving > 1.5 * l1_gt, (l1_moving, l1_gt)


def test_lidar_coverage_holes_and_agreement(rendered):
    moving_hits, moving_px, static_hits, static_px = 0, 0, 0, 0
    for r in rendered:
        k = r.key
        lidar, dense = r.lidar[k], r.depth[k]
        hit = lidar > 0
        below = r.below_horizon[k]
        coverage = hit[below].mean()
        assert 0.03 <= coverage <= 0.30, coverage
        assert not (hit & (dense == 0)).any(), "return from the sky"
        assert not (hit & r.glass[k]).any(), "return from glass"
        assert not (hit & (dense > 80)).any(), "return beyond 80 m"
        np.testing.assert_allclose(lidar[hit], dense[hit], atol=0.01)
        dyn = r.dynamic[k]
        moving_hits += (hit & dyn).sum()
        moving_px += dyn.sum()
        static = below & ~dyn & (dense > 0)
        static_hits += (hit & static).sum()
        static_px += static.sum()
    assert moving_px > 200
    assert moving_hits / moving_px < 0.75 * static_hits / static_px


def test_lidar_coverage_at_the_paper_size():
    ds = SynthDrive(1, frames=2, size=(192, 1088), seed=4, gt="lidar")
    r = ds.render(0)
    hit = r.lidar[r.key] > 0
    assert 0.03 <= hit[r.below_horizon[r.key]].mean() <= 0.30


def test_stereo_partner_renders_the_same_scene():
    ds = SynthDrive(1, frames=2, size=(32, 96), seed=2)
    scene = ds.scene(0)
    r = ds.render(0)
    again = render_clip(scene, (32, 96), np.random.default_rng([2, 0, 1]), poses=scene.poses)
    assert np.array_equal(again.depth, r.depth) and np.array_equal(again.images, r.images)


def test_filtered_patterns_equal_the_box_average():
    x = np.linspace(-3.0, 7.0, 101).astype(np.float32)
    for fp in (0.01, 0.3, 2.5):
        fine = x[:, None] + np.linspace(-fp / 2, fp / 2, 4001)[None, :]
        ref = (np.mod(fine, 1.5) < 0.4).mean(1)
        np.testing.assert_allclose(pulse(x, 1.5, 0.4, np.full_like(x, fp)), ref, atol=3e-3)
        ref_band = ((fine >= 0.2) & (fine <= 1.1)).mean(1)
        np.testing.assert_allclose(band(x, 0.2, 1.1, np.full_like(x, fp)), ref_band, atol=3e-3)
    # Noise finer than the footprint fades out instead of aliasing.
    y = np.zeros_like(x)
    assert np.abs(fbm2(x, y, np.full_like(x, 50.0), 4.0)).max() == 0
    assert np.abs(fbm2(x, y, np.full_like(x, 0.01), 4.0)).std() > 0.05


def _step_lengths(scenes):
    """Distance the camera travels from the keyframe to the next frame, per scene (metres)."""
    out = []
    for s in scenes:
        centres = [-(p[:3, :3].T @ p[:3, 3]) for p in s.poses]
        out.append(float(np.linalg.norm(centres[s.key + 1] - centres[s.key])))
    return np.array(out)


def test_camera_speed_range_sets_the_distance_per_frame():
    rngs = lambda: [np.random.default_rng([7, i, 0]) for i in range(12)]  # noqa: E731
    default = _step_lengths(sample_scene(r, 5) for r in rngs())
    slow = _step_lengths(sample_scene(r, 5, speed=(0.0, 0.1)) for r in rngs())
    # speed +- half the largest acceleration (0.02 m), plus the height jitter (0.02 m)
    assert default.min() > 0.5 - 0.05 and default.max() < 1.5 + 0.05
    assert slow.max() < 0.1 + 0.05
    # the default range is the standing splits' (same clips as before the option existed)
    a = SynthDrive(2, frames=3, size=(32, 96), seed=3)[1]
    b = SynthDrive(2, frames=3, size=(32, 96), seed=3, speed=(0.5, 1.5))[1]
    assert torch.equal(a.images, b.images) and torch.equal(a.poses, b.poses)
    with pytest.raises(ValueError, match="speed"):
        SynthDrive(2, speed=(1.0, 0.5))
    with pytest.raises(ValueError, match="speed"):
        SynthDrive(2, speed=0.3)


@pytest.mark.parametrize("split, t01, mean", [("train", [-0.001582, -0.012035, 2.266458], 126.8019),
                                              ("test", [0.003911, -0.038183, 2.865511], 132.8299)])
def test_standing_splits_keep_their_clips(split, t01, mean):
    # recorded values of clip 5: a change to the generator that moves the standing benchmark fails here
    clip = SynthDrive.split(split, size=(32, 96))[5]
    t = relative_pose(clip.poses[0], clip.poses[1])[:3, 3]
    assert torch.allclose(t, torch.tensor(t01), atol=2e-5), t
    assert clip.images[0].mean().item() == pytest.approx(mean, abs=2e-3)
    assert clip.meta["sequence"] == f"synthdrive-{SPLITS[split][0]}-000005"
