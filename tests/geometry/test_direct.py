"""Direct photometric pose refinement against known scenes: an exact rotation and a rendered clip."""

import math

import pytest
import torch

from deepv2cd.geometry import relative_pose, rotate_view, rotation_angle, se3_exp, so3_exp
from deepv2cd.geometry.direct import PhotometricRefinement, grey, refine_poses_photometric


def _texture(h: int, w: int, seed: int = 0) -> torch.Tensor:
    """A smooth random RGB texture in [0, 255]: blurred noise, so image gradients exist at every scale."""
    g = torch.Generator().manual_seed(seed)
    noise = torch.rand(1, 3, h // 4, w // 4, generator=g)
    img = torch.nn.functional.interpolate(noise, size=(h, w), mode="bicubic", align_corners=False)
    img = img - img.amin()
    return img / img.amax() * 255


def test_grey_is_itu601_luma():
    rgb = torch.tensor([255.0, 0.0, 0.0]).view(3, 1, 1), torch.tensor([0.0, 0.0, 255.0]).view(3, 1, 1)
    assert grey(rgb[0]).item() == pytest.approx(0.299 * 255)
    assert grey(rgb[1]).item() == pytest.approx(0.114 * 255)


def _rotated_pair(w, gain=1.0, offset=0.0):
    """A keyframe and the exact view after the rotation ``exp(w)``, brightness ``gain I + offset``."""
    H, W, m = 96, 128, 32
    R = so3_exp(torch.tensor([w]))
    # rendered with a margin and cropped, so no pixel of the crop comes from outside the large view
    big = _texture(H + 2 * m, W + 2 * m, seed=1)
    K_big = torch.tensor([[100.0, 100.0, 63.5 + m, 47.5 + m]])
    crop = lambda x: x[..., m:m + H, m:m + W]  # noqa: E731
    images = torch.stack([crop(big), gain * crop(rotate_view(big, K_big, R)) + offset], dim=1)
    return images, torch.tensor([[100.0, 100.0, 63.5, 47.5]]), R[0]


def _rotation_error_deg(T, R):
    true = torch.eye(4)
    true[:3, :3] = R
    return math.degrees(rotation_angle(relative_pose(true[None], T[None]))[0].item())


def test_a_brightness_change_is_solved_with_the_pose():
    images, K, R = _rotated_pair([0.01, -0.02, 0.005], gain=0.8, offset=20.0)
    poses = torch.eye(4).expand(1, 2, 4, 4).clone()
    depth = torch.full((1, 96, 128), 4.0)
    on, info = refine_poses_photometric(images, depth, poses, K, PhotometricRefinement(brightness_prior=None))
    off, info_off = refine_poses_photometric(images, depth, poses, K, PhotometricRefinement(brightness=False))
    assert torch.equal(info_off["brightness"], torch.zeros(1, 1, 2))
    err_on, err_off = _rotation_error_deg(on[0, 1], R), _rotation_error_deg(off[0, 1], R)
    assert err_on < 0.05 and err_on < 0.5 * err_off, (err_on, err_off)
    # I_j = 0.8 I_0 + 20: the fitted (1 + a) I_0 + b must match it over the keyframe's grey levels to
    # about a grey level (the two bilinear resamplings of the rendered view smooth it a little, which
    # lowers the fitted gain, as any regression on a noisy regressor)
    a, b = info["brightness"][0, 0]
    key = grey(images[0, 0])
    assert ((1 + a) * key + b - (0.8 * key + 20)).abs().mean() < 1.5


def test_the_brightness_prior_holds_a_and_b_to_their_scale():
    # the same pair under the default prior (0.1, 10) and a prior 100x tighter: the gain and offset
    # found shrink towards zero as the prior tightens, and the default's stay near the truth
    images, K, R = _rotated_pair([0.01, -0.02, 0.005], gain=0.9, offset=10.0)
    poses = torch.eye(4).expand(1, 2, 4, 4).clone()
    depth = torch.full((1, 96, 128), 4.0)
    _, loose = refine_poses_photometric(images, depth, poses, K)  # the default: brightness on
    _, tight = refine_poses_photometric(images, depth, poses, K, PhotometricRefinement(brightness_prior=(1e-3, 0.1)))
    a, b = loose["brightness"][0, 0]
    key = grey(images[0, 0])
    assert ((1 + a) * key + b - (0.9 * key + 10)).abs().mean() < 1.5
    assert tight["brightness"][0, 0].abs().max() < 0.1 * loose["brightness"][0, 0].abs().max()
    with pytest.raises(ValueError, match="brightness_prior"):
        PhotometricRefinement(brightness_prior=(0.1, 0.0))


def test_pure_rotation_is_recovered_from_identity():
    # a pure rotation moves pixels independently of depth, so any depth will do and the new view is
    # exact (rotate_view); starting from identity the refinement must find the rotation
    H, W, m = 96, 128, 32
    w = torch.tensor([[0.01, -0.02, 0.005]])  # about 1.3 degrees
    R = so3_exp(w)
    # rendered with a margin and cropped, so no pixel of the crop comes from outside the large view
    big = _texture(H + 2 * m, W + 2 * m, seed=1)
    K_big = torch.tensor([[100.0, 100.0, 63.5 + m, 47.5 + m]])
    crop = lambda x: x[..., m:m + H, m:m + W]  # noqa: E731
    images = torch.stack([crop(big), crop(rotate_view(big, K_big, R))], dim=1)
    K = torch.tensor([[100.0, 100.0, 63.5, 47.5]])
    poses = torch.eye(4).expand(1, 2, 4, 4).clone()
    refined, info = refine_poses_photometric(images, torch.full((1, H, W), 4.0), poses, K)
    T = refined[0, 1]
    true = torch.eye(4)
    true[:3, :3] = R[0]
    err_deg = math.degrees(rotation_angle(relative_pose(true[None], T[None]))[0].item())
    assert err_deg < 0.05, err_deg  # from 1.3 degrees
    assert T[:3, 3].norm() < 0.02  # no translation invented
    assert (info["cost_after"] < 0.2 * info["cost_before"]).all()


def test_rendered_clip_poses_improve_from_a_perturbation():
    from deepv2cd.data import SynthDrive

    clip = SynthDrive(num_clips=1, frames=3, size=(64, 192), seed=3, gt="dense")[0]
    gt = clip.poses[None]
    delta = torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                          [0.05, -0.03, 0.10, 0.006, -0.008, 0.004],
                          [-0.04, 0.02, -0.08, -0.005, 0.007, -0.006]])
    start = se3_exp(delta)[None] @ gt
    refined, info = refine_poses_photometric(clip.images[None], clip.depth[None], start, clip.intrinsics[None])

    def rot_err(P):  # degrees, per neighbour, of the keyframe-relative motion
        rel = lambda X: X[0, 1:] @ torch.linalg.inv(X[0, :1])  # noqa: E731
        return torch.rad2deg(rotation_angle(relative_pose(rel(gt), rel(P))))

    before, after = rot_err(start), rot_err(refined)
    assert (after < 0.25 * before).all(), (before, after)
    assert (info["cost_after"] < info["cost_before"]).all()
    # the keyframe's pose is held fixed
    assert torch.equal(refined[0, 0], start[0, 0])


def test_an_exposure_change_between_frames_does_not_pull_the_pose():
    # a rendered clip whose neighbours were exposed 8 % brighter and 8 % darker than the keyframe
    # (a camera's auto exposure): with the brightness model the perturbed poses are recovered as in
    # the fixed-exposure test above; without it they are not
    from deepv2cd.data import SynthDrive

    clip = SynthDrive(num_clips=1, frames=3, size=(64, 192), seed=3, gt="dense")[0]
    images = (clip.images * torch.tensor([1.0, 1.08, 0.92]).view(3, 1, 1, 1)).clamp(0, 255)[None]
    gt = clip.poses[None]
    delta = torch.tensor([[0.0] * 6, [0.05, -0.03, 0.10, 0.006, -0.008, 0.004],
                          [-0.04, 0.02, -0.08, -0.005, 0.007, -0.006]])
    start = se3_exp(delta)[None] @ gt

    def rot_err(P):
        rel = lambda X: X[0, 1:] @ torch.linalg.inv(X[0, :1])  # noqa: E731
        return torch.rad2deg(rotation_angle(relative_pose(rel(gt), rel(P))))

    on, info = refine_poses_photometric(images, clip.depth[None], start, clip.intrinsics[None])
    off, _ = refine_poses_photometric(images, clip.depth[None], start, clip.intrinsics[None],
                                      PhotometricRefinement(brightness=False))
    before, err_on, err_off = rot_err(start), rot_err(on), rot_err(off)
    assert (err_on < 0.25 * before).all(), (before, err_on)
    assert err_on.mean() < 0.5 * err_off.mean(), (err_on, err_off)
    # the gains found: 1 + a near 1.08 and 0.92 (the offsets b take up the clipped highlights)
    gain = 1 + info["brightness"][0, :, 0]
    assert torch.allclose(gain, torch.tensor([1.08, 0.92]), atol=0.03), gain


def test_never_worse_and_identity_stays():
    # identical frames: identity is the optimum and must not move
    img = _texture(48, 64, seed=2)
    images = torch.stack([img, img, img], dim=1)
    poses = torch.eye(4).expand(1, 3, 4, 4).clone()
    K = torch.tensor([[50.0, 50.0, 31.5, 23.5]])
    refined, info = refine_poses_photometric(images, torch.full((1, 48, 64), 3.0), poses, K)
    assert torch.allclose(refined, poses, atol=1e-6)
    # unrelated frames: whatever the steps do, the cost never rises
    images = torch.stack([img, _texture(48, 64, seed=3)], dim=1)
    _, info = refine_poses_photometric(images, torch.full((1, 48, 64), 3.0), poses[:, :2], K)
    assert (info["cost_after"] <= info["cost_before"] + 1e-6).all()


def test_bad_input_is_refused_in_one_line():
    img = torch.rand(1, 1, 3, 32, 32)
    K = torch.tensor([[30.0, 30, 15.5, 15.5]])
    with pytest.raises(ValueError, match="at least one neighbour"):
        refine_poses_photometric(img, torch.ones(1, 32, 32), torch.eye(4)[None, None], K)
    with pytest.raises(ValueError, match="depth"):
        refine_poses_photometric(img.expand(1, 2, 3, 32, 32), torch.ones(1, 16, 32),
                                 torch.eye(4).expand(1, 2, 4, 4), K)
    with pytest.raises(ValueError, match="levels"):
        PhotometricRefinement(levels=0)


def test_uncertainty_weights_closed_form():
    from deepv2cd.geometry import uncertainty_weights

    u = torch.tensor([[[0.5, 1.0, 1.0, 2.0, 4.0]]])
    expected = 1 / (1 + (u / 1.0) ** 2)  # the median is 1
    assert torch.allclose(uncertainty_weights(u), expected)
    assert torch.allclose(uncertainty_weights(7.0 * u), expected)  # scale-free: any unit
    for bad in (-u, u * float("nan")):
        with pytest.raises(ValueError, match="uncertainty"):
            uncertainty_weights(bad)


def _moved_block_scene():
    """A pure rotation whose neighbour shows, in a third of the view, a block shifted 5 pixels."""
    images, K, R = _rotated_pair([0.01, -0.02, 0.005])
    moved = images.clone()
    moved[0, 1, :, 20:80, 10:60] = images[0, 1, :, 20:80, 15:65]
    return moved, K, R, torch.eye(4).expand(1, 2, 4, 4).clone(), torch.full((1, 96, 128), 4.0)


def test_pixel_weights_silence_a_region_that_moves_on_its_own():
    # a pure rotation, but a third of the neighbour shows something that moved by itself (a block
    # of the view shifted 5 pixels): weighing it out recovers the rotation; weighing every pixel
    # alike, the block pulls the pose
    moved, K, R, poses, depth = _moved_block_scene()
    settings = PhotometricRefinement(brightness=False)
    weights = torch.ones(1, 96, 128)
    weights[0, 14:86, 4:66] = 0.0  # the block, with the margin the rotation moves it by
    plain, _ = refine_poses_photometric(moved, depth, poses, K, settings)
    masked, info = refine_poses_photometric(moved, depth, poses, K, settings, weights)
    rescaled, _ = refine_poses_photometric(moved, depth, poses, K, settings, 10.0 * weights)
    err_plain, err_masked = _rotation_error_deg(plain[0, 1], R), _rotation_error_deg(masked[0, 1], R)
    assert err_masked < 0.02 and err_masked < 0.5 * err_plain, (err_masked, err_plain)
    assert torch.allclose(rescaled, masked, atol=1e-6)  # only the weights' ratios count
    with pytest.raises(ValueError, match="weights"):
        refine_poses_photometric(moved, depth, poses, K, settings, torch.zeros(1, 96, 128))
    with pytest.raises(ValueError, match="weights"):
        refine_poses_photometric(moved, depth, poses, K, settings, torch.ones(1, 48, 64))


def test_tukeys_biweight_matches_its_closed_form():
    # a flat keyframe and a neighbour offset by known residuals, at the identity pose: the cost and
    # the robust weights are the biweight's, rho = c^2 / 6 (1 - (1 - (r / c)^2)^3), w = (1 - (r / c)^2)^2
    from deepv2cd.geometry.camera import backproject
    from deepv2cd.geometry.direct import _residuals

    r = torch.tensor([0.0, 3.0, 9.0, 17.0, 18.0, 40.0, -9.0, -100.0]).repeat(4, 1)[None].double()  # [1, 4, 8]
    I_0 = torch.full_like(r, 100.0)
    K = torch.tensor([[8.0, 8.0, 3.5, 1.5]], dtype=torch.float64)
    points = backproject(torch.full_like(r, 2.0), K)
    grads = torch.zeros(1, 2, 4, 8, dtype=torch.float64)
    T, ab = torch.eye(4, dtype=torch.float64)[None], torch.zeros(1, 2, dtype=torch.float64)
    c = 18.0
    stacked = torch.cat([(I_0 + r)[:, None], grads], dim=1)  # the neighbour's image and its gradients
    res, w, *_, cost = _residuals(I_0, stacked, points, T, ab, K, PhotometricRefinement(brightness=False, tukey=c))
    u2 = (r / c).clamp(-1, 1) ** 2
    assert torch.allclose(res, r) and torch.allclose(w, (1 - u2) ** 2)
    assert torch.allclose(cost, (c * c / 6 * (1 - (1 - u2) ** 3)).mean().reshape(1))
    assert w[0, 0, 5] == 0 and w[0, 0, 7] == 0  # beyond the cut-off: no force at all


def test_tukeys_biweight_lets_a_region_that_moves_on_its_own_pull_less():
    # the scene of the weights test above without any weights: Huber's norm lets the moved block
    # pull the pose with a constant force, Tukey's biweight (the default) with less
    moved, K, R, poses, depth = _moved_block_scene()
    huber, _ = refine_poses_photometric(moved, depth, poses, K, PhotometricRefinement(brightness=False, tukey=None))
    tukey, info = refine_poses_photometric(moved, depth, poses, K, PhotometricRefinement(brightness=False))
    err_huber, err_tukey = _rotation_error_deg(huber[0, 1], R), _rotation_error_deg(tukey[0, 1], R)
    assert err_tukey < 0.75 * err_huber, (err_tukey, err_huber)
    assert (info["cost_after"] < info["cost_before"]).all()
    with pytest.raises(ValueError, match="tukey"):
        PhotometricRefinement(tukey=0.0)


def test_photometric_jacobian_is_the_gradient_times_the_point_jacobians():
    # the columns written out against dI/du J_u + dI/dv J_v of point_jacobians, and against finite
    # differences of the projection under exp(xi)
    from deepv2cd.geometry.camera import project, transform_points
    from deepv2cd.geometry.direct import photometric_jacobian
    from deepv2cd.geometry.solver import point_jacobians

    g = torch.Generator().manual_seed(3)
    X = torch.randn(2, 50, 3, generator=g, dtype=torch.float64)
    X[..., 2] = X[..., 2].abs() * 4 + 1
    grads = torch.randn(2, 50, 2, generator=g, dtype=torch.float64) * 20
    K = torch.tensor([[100.0, 90.0, 60.0, 40.0], [50.0, 55.0, 30.0, 20.0]], dtype=torch.float64)
    J = photometric_jacobian(X, grads, K)
    ju, jv = point_jacobians(X, K)
    torch.testing.assert_close(J, grads[..., :1] * ju + grads[..., 1:] * jv)
    eps = 1e-6
    for k in range(6):
        xi = torch.zeros(2, 6, dtype=torch.float64)
        xi[:, k] = eps
        plus = project(transform_points(se3_exp(xi), X), K)
        minus = project(transform_points(se3_exp(-xi), X), K)
        duv = (plus - minus) / (2 * eps)  # [2, 50, 2]
        torch.testing.assert_close(J[..., k], (duv * grads).sum(-1), rtol=1e-5, atol=1e-5)
    out = torch.full((2, 50, 8), 7.0, dtype=torch.float64)
    assert photometric_jacobian(X, grads, K, out=out) is out and (out[..., 6:] == 7).all()
