"""Training augmentation keeps the clip's geometry exact: checked by warping with the true depth."""

import math

import pytest
import torch

from deepv2cd.data import SynthDrive
from deepv2cd.geometry import relative_pose, rotate_view, rotation_angle, warp
from deepv2cd.train.augment import augment_clip, flip_clip, frame_augment, motion_augment
from deepv2cd.train.config import AugmentConfig, load_config_dict


@pytest.fixture(scope="module")
def clip():
    return SynthDrive(2, frames=5, size=(64, 192), seed=5)[1]


def _photometric(clip, identity=False, coverage=None):
    """Mean L1 of each neighbour warped into the keyframe with the true depth (and poses).

    ``coverage``: ``[N, 1, H, W]``, 1 where a neighbour's pixel saw the scene (a turned view has
    empty corners); pixels that sample the empty part are left out.
    """
    depth = clip.depth_dense[None]
    errors = []
    for j in range(1, clip.num_frames):
        T = torch.eye(4) if identity else relative_pose(clip.poses[0], clip.poses[j])
        warped, valid = warp(clip.images[j][None], depth, T[None], clip.intrinsics[None])
        if coverage is not None:
            seen, _ = warp(coverage[j][None], depth, T[None], clip.intrinsics[None])
            valid &= seen[:, 0] > 0.999
        errors.append((warped - clip.images[0][None]).abs().mean(1)[valid].mean().item())
    return torch.tensor(errors)


def _turns(before, after):
    """``[N, 3, 3]``: the rotation each neighbour was turned by, read off the poses.

    A neighbour's new pose is ``[R | 0]`` times its old pose or, for a still frame, the keyframe's;
    the source is the one the new pose differs from by a pure rotation.
    """
    turns = [torch.eye(3)]
    for j in range(1, before.num_frames):
        for source in (before.poses[j], before.poses[0]):
            T = after.poses[j] @ torch.linalg.inv(source)
            if T[:3, 3].norm() < 1e-4:
                turns.append(T[:3, :3])
                break
        else:
            raise AssertionError(f"frame {j}: the new pose is no pure rotation of the old one or the keyframe's")
    return torch.stack(turns)


def _coverage(before, after):
    """Which pixels of each turned neighbour come from inside its source view."""
    n, _, h, w = before.images.shape
    return rotate_view(torch.ones(n, 1, h, w), before.intrinsics.expand(n, 4), _turns(before, after))


def test_rotated_and_still_frames_keep_the_true_warp_exact(clip):
    cfg = AugmentConfig(rotation_deg=5.0, rotation_p=1.0, still_p=0.5)
    out = motion_augment(clip, cfg, torch.Generator().manual_seed(1))
    # the keyframe and its supervision are untouched
    assert torch.equal(out.images[0], clip.images[0]) and torch.equal(out.poses[0], clip.poses[0])
    assert torch.equal(out.depth, clip.depth)
    # some neighbours were made still (their source is the keyframe), some not
    key_R, key_t = clip.poses[0][:3, :3], clip.poses[0][:3, 3]
    still = [torch.allclose(out.poses[j][:3, 3], out.poses[j][:3, :3] @ key_R.T @ key_t, atol=1e-4)
             for j in range(1, 5)]
    assert any(still) and not all(still)
    # every neighbour turned by up to 5 degrees per axis (so at most 5 * sqrt(3) in all) and by some
    rel_rot = [math.degrees(rotation_angle(torch.block_diag(R, torch.ones(1))).item()) for R in _turns(clip, out)[1:]]
    assert all(0.1 < r <= 5 * math.sqrt(3) + 1e-3 for r in rel_rot), rel_rot
    # with the new poses the true warp still reproduces the keyframe as well as before, while the
    # old poses no longer do
    coverage = _coverage(clip, out)
    before, after = _photometric(clip), _photometric(out, coverage=coverage)
    assert (after < before.max() * 1.3 + 1.0).all(), (before, after)
    stale = replace_poses(out, clip.poses)
    assert (_photometric(stale, coverage=coverage) > 2 * after).all()


def replace_poses(clip, poses):
    from dataclasses import replace

    return replace(clip, poses=poses)


def test_a_still_frame_is_the_keyframe_with_its_pose(clip):
    cfg = AugmentConfig(rotation_deg=0.0, still_p=1.0)
    out = motion_augment(clip, cfg, torch.Generator().manual_seed(0))
    assert torch.equal(out.images[1:], clip.images[:1].expand(4, -1, -1, -1))
    assert torch.equal(out.poses[1:], clip.poses[:1].expand(4, -1, -1))


def test_motion_augmentation_is_off_by_default_and_deterministic(clip):
    gen = torch.Generator().manual_seed(0)
    state = gen.get_state()
    assert motion_augment(clip, AugmentConfig(), gen) is clip
    assert torch.equal(gen.get_state(), state)  # no draw taken: colour and flips stay as they were
    cfg = AugmentConfig(rotation_deg=3.0, still_p=0.2)
    a = augment_clip(clip, cfg, torch.Generator().manual_seed(7))
    b = augment_clip(clip, cfg, torch.Generator().manual_seed(7))
    c = augment_clip(clip, cfg, torch.Generator().manual_seed(8))
    assert torch.equal(a.images, b.images) and torch.equal(a.poses, b.poses)
    assert not torch.equal(a.poses, c.poses)


def test_motion_augmentation_is_refused_in_semi_supervised_stages():
    data = {"augment": {"still_p": 0.1}, "stages": [{"name": "s", "steps": 1, "mode": "semi"}]}
    with pytest.raises(ValueError, match=r"stages\.0\.mode"):
        load_config_dict(data)


def test_flip_keeps_the_true_warp_exact(clip):
    flipped = flip_clip(clip)
    assert torch.allclose(_photometric(flipped), _photometric(clip), rtol=0.2, atol=0.5)
    assert (_photometric(flipped, identity=True) > 2 * _photometric(flipped)).all()


@pytest.mark.parametrize("key, value", [("augment.rotation_p", 1.5), ("augment.still_p", -0.1),
                                        ("augment.rotation_deg", 90), ("augment.frame_gain", 0.7),
                                        ("augment.blur_p", 2.0), ("augment.blur_px", 2), ("augment.blur_px", 4.5)])
def test_bad_augmentation_settings_are_named(key, value):
    section, name = key.split(".")
    data = {"stages": [{"name": "s", "steps": 1}], section: {name: value}}
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        load_config_dict(data)


def test_frame_gain_scales_each_frame_by_its_own_factor(clip):
    cfg = AugmentConfig(frame_gain=0.1)
    images = clip.images.clamp(1.0, 200.0)  # away from 0 and 255, so that no level is clipped
    out = frame_augment(images, cfg, torch.Generator().manual_seed(3))
    ratio = out / images
    factors = ratio.flatten(1).mean(1)
    assert torch.allclose(ratio, factors.view(-1, 1, 1, 1).expand_as(ratio), atol=1e-5)  # one factor a frame
    assert ((factors - 1).abs() <= 0.1 + 1e-6).all() and factors.unique().numel() == clip.num_frames


def test_frame_blur_is_a_centred_streak_that_keeps_the_light():
    """A point of light becomes a line through it: the same total, the same centroid, 3 to blur_px long."""
    image = torch.zeros(4, 3, 41, 41)
    image[:, :, 20, 20] = 255.0
    cfg = AugmentConfig(blur_p=1.0, blur_px=9)
    out = frame_augment(image, cfg, torch.Generator().manual_seed(1))
    v, u = torch.meshgrid(torch.arange(41.0), torch.arange(41.0), indexing="ij")
    for frame in out[:, 0]:
        assert frame.sum().item() == pytest.approx(255.0, rel=1e-4)
        assert (frame * u).sum().item() / frame.sum().item() == pytest.approx(20.0, abs=1e-3)
        assert (frame * v).sum().item() / frame.sum().item() == pytest.approx(20.0, abs=1e-3)
        lit = frame > 1e-3
        reach = torch.sqrt((u[lit] - 20) ** 2 + (v[lit] - 20) ** 2).max().item()
        assert 1.0 <= reach <= 9 / 2 * math.sqrt(2)
    assert not torch.equal(out[0], out[1]) or not torch.equal(out[1], out[2])  # angles and lengths differ


def test_frame_augmentation_is_off_by_default_and_deterministic(clip):
    gen = torch.Generator().manual_seed(0)
    plain = augment_clip(clip, AugmentConfig(color=False, flip=False), gen)
    assert torch.equal(plain.images, clip.images)
    cfg = AugmentConfig(color=False, flip=False, frame_gain=0.1, blur_p=0.5)
    a = augment_clip(clip, cfg, torch.Generator().manual_seed(7))
    b = augment_clip(clip, cfg, torch.Generator().manual_seed(7))
    assert torch.equal(a.images, b.images) and not torch.equal(a.images, clip.images)
    assert torch.equal(a.poses, clip.poses) and torch.equal(a.depth, clip.depth)
