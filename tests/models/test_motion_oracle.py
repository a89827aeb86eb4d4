"""The motion network's Gauss-Newton path: an oracle residual flow must give back the true poses.

The residual-flow network is replaced by the exact correction ``Psi(g_true) - Psi(g_current)``
with full confidence; fed the true depth, the model's Flow-SE3 updates must then converge to the
ground-truth poses of a ray-cast scene, in metres.
"""

import pytest
import torch
import torch.nn.functional as F
from corridor_scene import render_corridor

from deepv2cd.geometry import frame_graph, relative_pose, reproject, rotation_angle, scale_intrinsics, se3_exp
from deepv2cd.models import DeepV2cD, ModelConfig, scale_translation

H, W, N = 64, 128, 3


@pytest.fixture(scope="module")
def scene():
    images, depths, poses, K = render_corridor(H, W, N)
    model = DeepV2cD(ModelConfig.preset("cpu").replace(height=H, width=W)).eval()
    return model, images, depths, poses, K


def _oracle(model, depths, poses, K, mode):
    s = model.config.depth_scale
    Z4 = F.avg_pool2d(depths[:, None] * s, 4)[:, 0]  # the depth at the motion network's resolution
    K4 = scale_intrinsics(K, 0.25)
    g = scale_translation(poses, s)
    ii, jj = frame_graph(N, mode)
    target = reproject(Z4[ii], relative_pose(g[ii], g[jj]), K4.expand(len(ii), 4))[None]

    def flow(update, coords, valid):
        return target - coords, torch.full_like(coords, 12.0)

    return flow


def _errors(poses_m, truth):
    dt = (poses_m[0, :, :3, 3] - truth[:, :3, 3]).norm(dim=-1).max().item()
    dr = rotation_angle(poses_m[0] @ torch.linalg.inv(truth)).max().item()
    return dt, dr


@pytest.mark.parametrize("mode", ["keyframe", "global"])
@pytest.mark.parametrize("start", ["perturbed", "pose network"])
def test_oracle_flow_recovers_the_true_poses(scene, mode, start):
    model, images, depths, poses, K = scene
    torch.manual_seed(1)
    init = None
    if start == "perturbed":
        noise = torch.randn(1, N, 6) * torch.tensor([0.1, 0.1, 0.3, 0.02, 0.02, 0.02])
        noise[:, 0] = 0
        init = se3_exp(noise) @ poses[None]
    depth = depths[None, 0] if mode == "keyframe" else depths[None]
    with torch.no_grad():
        out = model.motion_only(images[None], depth, init, K[None], mode=mode,
                                flow_override=_oracle(model, depths, poses, K, mode))
    m = out.motion[0]
    assert len(m.poses) == 1 + model.config.flow_updates
    errs = [_errors(out.poses_in_metres(p), poses) for p in m.poses]
    t0, r0 = errs[0]
    t_end, r_end = errs[-1]
    assert t0 > 0.05 or r0 > 0.01  # it did start away from the truth
    assert t_end < 1e-3 and r_end < 1e-4, errs  # millimetres, 0.1 mrad
    assert torch.allclose(m.poses[-1][0, 0], torch.eye(4), atol=1e-6)


def test_confidence_zero_keeps_the_poses(scene):
    # with W = 0 the damped system gives a zero update: the weights really reach the solver
    model, images, depths, poses, K = scene
    oracle = _oracle(model, depths, poses, K, "keyframe")

    def no_confidence(update, coords, valid):
        flow, _ = oracle(update, coords, valid)
        return flow, torch.full_like(coords, -60.0)

    init = poses[None].clone()
    init[0, 1:, 2, 3] += 0.5
    with torch.no_grad():
        out = model.motion_only(images[None], depths[None, 0], init, K[None], flow_override=no_confidence)
    assert torch.allclose(out.poses_in_metres(out.motion[0].final_poses), init, atol=1e-5)


def test_pose_perturbation_moves_every_frame_but_the_keyframe(scene):
    model, images, depths, poses, K = scene
    delta = torch.tensor([[[0.3, 0.1, 0.2, 0.01, 0.02, 0.03]] * N])  # internal unit, keyframe's ignored

    def frozen(update, coords, valid):  # zero confidence: the updates keep the poses
        return torch.zeros_like(coords), torch.full_like(coords, -60.0)

    with torch.no_grad():
        out = model.motion_only(images[None], depths[None, 0], poses[None], K[None], pose_perturbation=delta,
                                flow_override=frozen)
    s = model.config.depth_scale
    expected = scale_translation(se3_exp(delta[0, 1:]) @ scale_translation(poses[1:], s), 1 / s)
    got = out.poses_in_metres(out.motion[0].poses[0])[0]
    assert torch.allclose(got[0], poses[0], atol=1e-6)
    assert torch.allclose(got[1:], expected, atol=1e-5)
