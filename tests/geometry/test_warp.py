"""Warping against an analytic scene: a textured plane seen from two known poses."""

import math

import torch

from deepv2cd.geometry import (
    backproject,
    pixel_grid,
    relative_pose,
    rotate_view,
    rotation_homography,
    se3_exp,
    se3_inverse,
    so3_exp,
    warp,
)

H, W = 48, 64
K = torch.tensor([[60.0, 60.0, 31.5, 23.5]], dtype=torch.float64)
# plane n . X = d in world coordinates (a wall 6 m ahead, slightly tilted)
N_WORLD = torch.tensor([0.1, -0.05, 1.0], dtype=torch.float64)
N_WORLD = N_WORLD / N_WORLD.norm()
D_WORLD = 6.0


def _texture(p):
    # smooth texture defined on the plane's own coordinates (world x, y), so every view sees the same
    x, y = p[..., 0], p[..., 1]
    return 128 + 60 * torch.sin(3.1 * x) * torch.cos(2.3 * y) + 40 * torch.sin(1.7 * x + 2.9 * y)


def _render(g):
    """Image and depth of the plane seen by camera g (world-to-camera)."""
    rays = backproject(torch.ones(1, H, W, dtype=torch.float64), K)[0]  # camera rays with z = 1
    g_inv = se3_inverse(g)
    R, c = g_inv[:3, :3], g_inv[:3, 3]  # camera-to-world rotation and centre
    dirs = rays @ R.T
    lam = (D_WORLD - N_WORLD @ c) / (dirs @ N_WORLD)  # ray parameter == depth, since rays have z = 1
    points = c + lam[..., None] * dirs
    return _texture(points)[None, None].float(), lam[None].float()


def test_identity_warp_returns_the_image():
    image = torch.rand(2, 3, H, W)
    depth = 1 + torch.rand(2, H, W)
    out, valid = warp(image, depth, torch.eye(4).expand(2, 4, 4), K.float().repeat(2, 1))
    assert valid.all()
    assert torch.allclose(out, image, atol=1e-5)


def test_true_depth_and_pose_reproduce_the_keyframe():
    g_key = torch.eye(4, dtype=torch.float64)
    g_j = se3_exp(torch.tensor([0.4, -0.1, 0.6, 0.02, 0.06, -0.01], dtype=torch.float64))
    img_key, depth_key = _render(g_key)
    img_j, _ = _render(g_j)
    T = relative_pose(g_key, g_j)[None].float()
    warped, valid = warp(img_j, depth_key, T, K.float())
    assert valid.float().mean() > 0.5
    err = ((warped - img_key).abs()[:, 0][valid]).mean() / img_key[:, 0][valid].mean()
    assert err < 1e-2

    wrong, valid_w = warp(img_j, depth_key * 1.5, T, K.float())
    err_wrong = ((wrong - img_key).abs()[:, 0][valid_w]).mean() / img_key[:, 0][valid_w].mean()
    assert err_wrong > 3 * err


def test_validity_mask_excludes_outside_and_bad_depth():
    image = torch.rand(1, 1, H, W)
    depth = torch.full((1, H, W), 4.0)
    depth[0, 0, 0] = 0.0
    depth[0, 0, 1] = -2.0
    T = torch.eye(4)[None].clone()
    T[0, 0, 3] = 4.0 * 10 / 60.0  # shift 10 pixels to the right in view j
    out, valid = warp(image, depth, T, K.float())
    grid = pixel_grid(H, W)
    expected = (grid[..., 0] + 10 <= W - 1)
    expected[0, 0] = expected[0, 1] = False
    assert torch.equal(valid[0], expected)
    assert torch.isfinite(out).all() and (out[0, 0][~valid[0]] == 0).all()
    assert math.isclose(out[0, 0, 5, 3].item(), image[0, 0, 5, 13].item(), rel_tol=1e-5)


def test_rotate_view_equals_rendering_the_turned_camera():
    # a camera turned about its centre: rendering the plane from [R | 0] g must equal the homography
    # of the image from g (kornia's warp_perspective), independent of the plane's depth
    g = se3_exp(torch.tensor([0.1, -0.05, 0.3, 0.01, 0.02, -0.01], dtype=torch.float64))
    R = so3_exp(torch.tensor([0.03, -0.04, 0.05], dtype=torch.float64))
    lift = torch.eye(4, dtype=torch.float64)
    lift[:3, :3] = R
    image, _ = _render(g)
    turned, _ = _render(lift @ g)
    out = rotate_view(image, K.float(), R[None].float())
    # interior pixels whose source lies well inside the old view
    uv = pixel_grid(H, W, torch.float64).reshape(-1, 2)
    hom = torch.linalg.inv(rotation_homography(K[0], R)) @ torch.cat([uv, torch.ones(len(uv), 1, dtype=uv.dtype)], 1).T
    src = (hom[:2] / hom[2]).T.reshape(H, W, 2)
    inside = (src[..., 0] > 1) & (src[..., 0] < W - 2) & (src[..., 1] > 1) & (src[..., 1] < H - 2)
    assert inside.float().mean() > 0.7
    err = (out[0, 0] - turned[0, 0]).abs()[inside]
    assert err.mean() < 1.0 and err.max() < 6.0  # bilinear resampling of a smooth texture
    # and the identity of no rotation, for a turn of the same size the error is large
    assert (image[0, 0] - turned[0, 0]).abs()[inside].mean() > 10 * err.mean()


def test_rotation_homography_moves_a_pixel_along_the_turned_ray():
    R = so3_exp(torch.tensor([0.0, 0.1, 0.0], dtype=torch.float64))  # yaw: the view turns about y
    Hm = rotation_homography(K[0], R)
    fx, cx = K[0, 0].item(), K[0, 2].item()
    p = Hm @ torch.tensor([cx, 20.0, 1.0], dtype=torch.float64)
    # the centre column's ray (0, ., 1) becomes R (0, ., 1): u' = cx + fx tan(0.1)
    assert abs(p[0] / p[2] - (cx + fx * math.tan(0.1))) < 1e-9
