"""The deepv2d-kitti preset (concatenated views, stacked pose regressor): builds, predicts, trains, saves."""

import pytest
import torch

from deepv2cd import losses as L
from deepv2cd.data import collate
from deepv2cd.data.synthdrive import SynthDrive
from deepv2cd.geometry import relative_pose, reproject, sample, scale_intrinsics
from deepv2cd.models import DeepV2cD, ModelConfig, scale_translation

# the preset's structure at a size the CPU tests afford (192 x 1088 is counted in test_parameters)
SMALL = dict(height=64, width=128)


@pytest.fixture(scope="module")
def kitti_model():
    torch.manual_seed(0)
    cfg = ModelConfig.preset("deepv2d-kitti")
    assert (cfg.volume_mode, cfg.pose_stack_frames, cfg.frames, cfg.volume_dim) == ("concat", True, 5, 48)
    return DeepV2cD(cfg.replace(**SMALL))


@pytest.fixture(scope="module")
def batch():
    return collate([SynthDrive.split("train", frames=5, size=(64, 128), gt="dense")[i] for i in range(2)])


def test_predicts_finite_depth_poses_and_uncertainty(kitti_model, batch):
    pred = kitti_model.predict(batch.images, batch.intrinsics, iterations=2)
    assert pred.depth.shape == (2, 64, 128) and pred.poses.shape == (2, 5, 4, 4)
    cfg = kitti_model.config
    assert torch.isfinite(pred.depth).all() and (pred.depth >= cfg.min_depth - 1e-4).all()
    assert (pred.depth <= cfg.max_depth + 1e-4).all()
    assert torch.isfinite(pred.sigma).all() and torch.allclose(pred.poses[:, 0], torch.eye(4).expand(2, 4, 4))


def test_trains_a_step(kitti_model, batch):
    model = DeepV2cD(kitti_model.config).train()
    model.load_state_dict(kitti_model.state_dict())
    s = model.config.depth_scale
    out = model(batch.images, batch.intrinsics, depth_init=L.fill_depth(batch.depth))
    loss, _ = L.depth_supervised_loss(out.depth, batch.depth * s, batch.images[:, 0])
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    loss.backward()
    assert torch.isfinite(loss)
    embed = model.depth.views_embed.weight
    assert embed.grad is not None and embed.grad.abs().sum() > 0
    pose_out = model.motion.pose_init.out.weight
    before = embed.detach().clone()
    opt.step()
    assert not torch.equal(before, embed.detach())
    assert pose_out.shape[0] == 6 * 4  # one regressor for the 4 non-key frames


def test_round_trips_through_save_and_from_pretrained(kitti_model, batch, tmp_path):
    kitti_model.save(tmp_path / "kitti")
    loaded = DeepV2cD.from_pretrained(tmp_path / "kitti")
    assert loaded.config == kitti_model.config
    a = kitti_model.predict(batch.images, batch.intrinsics, iterations=1)
    b = loaded.predict(batch.images, batch.intrinsics, iterations=1)
    assert torch.equal(a.depth, b.depth) and torch.equal(a.poses, b.poses)


def test_fixed_clip_length_is_a_clear_error(kitti_model, batch):
    with pytest.raises(ValueError, match="exactly 5 frames, got 3"):
        kitti_model.predict(batch.images[:, :3], batch.intrinsics)


def test_concat_volume_is_the_keyframe_then_every_warped_view(kitti_model, batch):
    """The 160-channel input of the 3D network: [F_key, Phi(F_1), ..., Phi(F_4)] per hypothesis."""
    net = kitti_model.depth.eval()
    captured = {}

    def keep(module, inputs, output):
        captured["x"] = inputs[0]

    handle = net.views_embed.register_forward_hook(keep)
    poses = scale_translation(batch.poses, kitti_model.config.depth_scale)
    with torch.no_grad():
        net(batch.images, poses, batch.intrinsics)
        feats = net.encoder(2 * batch.images.flatten(0, 1) / 255 - 1).view(2, 5, 32, 16, 32)
    handle.remove()
    views = captured["x"]
    assert views.shape == (2, 160, 32, 16, 32)
    assert torch.allclose(views[:, :32], feats[:, 0, :, None].expand(2, 32, 32, 16, 32), atol=1e-5)
    # frame 3 at hypothesis 7, warped here with the geometry functions alone
    T = relative_pose(poses[:, 0], poses[:, 3])
    plane = torch.full((2, 16, 32), float(net.depth_values[7]))
    expected = sample(feats[:, 3], reproject(plane, T, scale_intrinsics(batch.intrinsics, 0.25)))
    assert torch.allclose(views[:, 3 * 32:4 * 32, 7], expected, atol=1e-4)
