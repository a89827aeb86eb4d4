import pytest
import torch

from deepv2cd.geometry import (
    backproject,
    crop_intrinsics,
    flip_intrinsics,
    flip_poses,
    induced_flow,
    pixel_grid,
    project,
    reproject,
    resize_intrinsics,
    scale_intrinsics,
    se3_exp,
    se3_inverse,
    transform_points,
    translation_parallax,
)

K = torch.tensor([[120.0, 110.0, 31.5, 23.25]], dtype=torch.float64)


def _depth(B=1, H=24, W=32):
    return 2.0 + 8.0 * torch.rand(B, H, W, dtype=torch.float64)


def test_identity_reprojection_is_the_pixel_grid():
    depth = _depth()
    uv = reproject(depth, torch.eye(4, dtype=torch.float64)[None], K)
    assert torch.allclose(uv[0], pixel_grid(24, 32, torch.float64), atol=1e-12)


def test_project_backproject_roundtrip():
    depth = _depth(2)
    K2 = K.repeat(2, 1)
    uv = project(backproject(depth, K2), K2)
    assert torch.allclose(uv, pixel_grid(24, 32, torch.float64).expand(2, -1, -1, -1), atol=1e-10)
    assert torch.allclose(backproject(depth, K2)[..., 2], depth)


@pytest.mark.parametrize("tx", [0.1, -0.3, 1.0])
def test_flow_of_x_translation_is_fx_t_over_z(tx):
    depth = _depth()
    T = torch.eye(4, dtype=torch.float64)[None].clone()
    T[0, 0, 3] = tx
    flow = induced_flow(depth, T, K)
    assert torch.allclose(flow[..., 0], K[0, 0] * tx / depth, atol=1e-10)
    assert torch.allclose(flow[..., 1], torch.zeros_like(depth), atol=1e-10)


def test_reproject_matches_explicit_formula():
    depth = _depth()
    T = se3_exp(torch.tensor([[0.2, -0.1, 0.5, 0.05, -0.02, 0.1]], dtype=torch.float64))
    uv = reproject(depth, T, K)
    v, u = 7, 11
    fx, fy, cx, cy = K[0]
    z = depth[0, v, u]
    X = torch.tensor([(u - cx) / fx * z, (v - cy) / fy * z, z, 1.0], dtype=torch.float64)
    Xj = T[0] @ X
    expected = torch.stack([fx * Xj[0] / Xj[2] + cx, fy * Xj[1] / Xj[2] + cy])
    assert torch.allclose(uv[0, v, u], expected, atol=1e-10)


def test_points_behind_camera_are_invalid_and_finite():
    depth = _depth()
    depth[0, :4] = 0.0
    depth[0, 4:6] = -1.0
    T = torch.eye(4, dtype=torch.float64)[None]
    uv, valid = reproject(depth, T, K, return_valid=True)
    assert torch.isfinite(uv).all()
    assert not valid[0, :6].any() and valid[0, 6:].all()


def _random_points(n=50):
    return torch.stack([torch.rand(n) * 4 - 2, torch.rand(n) * 3 - 1.5, 2 + 6 * torch.rand(n)], -1).double()


def test_resize_maps_the_same_point_to_the_scaled_pixel():
    # a pixel's outer edges (u - 0.5, u + 0.5) scale with the image: centre u' = s (u + 0.5) - 0.5
    X = _random_points()[None]
    for old, new in [((375, 1242), (300, 1088)), ((192, 1088), (48, 272))]:
        Kn = resize_intrinsics(K, old, new)
        uv0, uv1 = project(X, K), project(X, Kn)
        sx, sy = new[1] / old[1], new[0] / old[0]
        assert torch.allclose(uv1[..., 0], sx * (uv0[..., 0] + 0.5) - 0.5, atol=1e-10)
        assert torch.allclose(uv1[..., 1], sy * (uv0[..., 1] + 0.5) - 0.5, atol=1e-10)
    assert torch.allclose(scale_intrinsics(K, 0.25), resize_intrinsics(K, (100, 100), (25, 25)))


def test_crop_shifts_pixels():
    X = _random_points()[None]
    uv0 = project(X, K)
    uv1 = project(X, crop_intrinsics(K, top=108, left=3))
    assert torch.allclose(uv1, uv0 - torch.tensor([3.0, 108.0], dtype=torch.float64), atol=1e-10)


def test_flip_mirrors_pixels_and_poses():
    W = 64
    X = _random_points()[None]
    D = torch.diag(torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64))
    uv = project(X, K)
    uv_f = project(X @ D, flip_intrinsics(K, W))
    assert torch.allclose(uv_f[..., 0], W - 1 - uv[..., 0], atol=1e-10)
    assert torch.allclose(uv_f[..., 1], uv[..., 1], atol=1e-10)
    # a world point seen by a posed camera: flipped pose and flipped point give the mirrored pixel
    g = se3_exp(torch.tensor([[0.3, 0.1, -0.4, 0.1, 0.2, -0.05]], dtype=torch.float64))
    Xw = _random_points()[None]
    Xc = transform_points(g, Xw)
    Xc_f = transform_points(flip_poses(g), Xw @ D)
    assert torch.allclose(Xc_f, Xc @ D, atol=1e-10)
    gf = flip_poses(g)
    assert torch.allclose(gf[0, :3, :3].det(), torch.tensor(1.0, dtype=torch.float64))
    assert torch.allclose(flip_poses(se3_inverse(g)), se3_inverse(gf), atol=1e-12)


def test_bad_inputs_name_the_argument():
    with pytest.raises(ValueError, match=r"depth: expected shape \[B, H, W\], got \[24, 32\]"):
        backproject(torch.ones(24, 32), K)
    with pytest.raises(ValueError, match=r"intrinsics: expected shape .*, got \[1, 3\]"):
        backproject(torch.ones(1, 4, 4), torch.ones(1, 3))
    with pytest.raises(ValueError, match="singular intrinsics"):
        backproject(torch.ones(1, 4, 4), torch.tensor([[0.0, 1.0, 2.0, 2.0]]))
    with pytest.raises(ValueError, match="intrinsics must be finite"):
        project(torch.ones(1, 5, 3), torch.tensor([[float("nan"), 1.0, 2.0, 2.0]]))
    with pytest.raises(ValueError, match="T_ij"):
        reproject(torch.ones(1, 4, 4), torch.eye(3)[None], torch.tensor([[1.0, 1.0, 2.0, 2.0]]))


def test_translation_parallax_closed_forms():
    """A turn gives no parallax at any depth; a sideways step over a wall at Z gives fx t / Z; a step
    forward moves a pixel by its distance from the principal point times t / (Z - t)."""
    depth = _depth()
    turn = se3_exp(torch.tensor([[0.0, 0.0, 0.0, 0.05, -0.08, 0.02]], dtype=torch.float64))
    assert translation_parallax(depth, turn, K).abs().max() < 1e-9
    wall = torch.full((1, 24, 32), 4.0, dtype=torch.float64)
    side = torch.eye(4, dtype=torch.float64)[None].clone()
    side[0, 0, 3] = 0.2
    p, valid = translation_parallax(wall, side, K, return_valid=True)
    assert valid.all() and torch.allclose(p, torch.full_like(p, 120.0 * 0.2 / 4.0), atol=1e-9)
    ahead = torch.eye(4, dtype=torch.float64)[None].clone()
    ahead[0, 2, 3] = -0.5  # the point comes 0.5 m closer: x' - c = (x - c) Z / (Z - 0.5)
    uv = pixel_grid(24, 32, torch.float64)
    radius = torch.stack([(uv[..., 0] - K[0, 2]), (uv[..., 1] - K[0, 3])], -1).norm(dim=-1)
    expected = radius * (4.0 / 3.5 - 1.0)
    assert torch.allclose(translation_parallax(wall, ahead, K)[0], expected, atol=1e-9)


def test_translation_parallax_matches_kornia_under_a_general_motion():
    kc = pytest.importorskip("kornia.geometry.camera")
    depth = _depth()
    T = se3_exp(torch.tensor([[0.3, -0.1, 0.4, 0.04, -0.06, 0.03]], dtype=torch.float64))
    Km = torch.tensor([[120.0, 0, 31.5], [0, 110.0, 23.25], [0, 0, 1]], dtype=torch.float64)
    uv = pixel_grid(24, 32, torch.float64).reshape(-1, 2)
    X = kc.unproject_points(uv, depth.reshape(-1, 1), Km, normalize=False)
    R, t = T[0, :3, :3], T[0, :3, 3]
    moved = kc.project_points(X @ R.T + t, Km)
    turned = kc.project_points(X @ R.T, Km)
    expected = (moved - turned).norm(dim=-1).reshape(1, 24, 32)
    assert torch.allclose(translation_parallax(depth, T, K), expected, atol=1e-8)
