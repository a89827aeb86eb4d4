"""Shared helpers of the data tests."""

import pytest
import torch

from deepv2cd.geometry import backproject, relative_pose, reproject, transform_points


def _visible(r, j):
    """Keyframe pixels of a rendered clip ``r`` whose point is seen (not occluded) in frame j, and T_kj."""
    k = r.key
    poses = torch.from_numpy(r.poses)
    T = relative_pose(poses[k][None], poses[j][None]).float()
    K = torch.from_numpy(r.intrinsics).float()[None]
    depth = torch.from_numpy(r.depth[k])[None]
    X = transform_points(T, backproject(depth, K))
    uv, ok = reproject(depth, T, K, return_valid=True)
    h, w = depth.shape[1:]
    ui, vi = uv[..., 0].round().long(), uv[..., 1].round().long()
    inside = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h) & ok
    dj = torch.from_numpy(r.depth[j])[vi.clamp(0, h - 1), ui.clamp(0, w - 1)]
    seen = inside & (dj > 0) & ((dj - X[..., 2]).abs() < 0.05 * X[..., 2])
    return seen[0], T


@pytest.fixture
def visible_in():
    """``visible_in(rendered, j) -> (seen [H, W], T_kj)``: the keyframe pixels frame j sees."""
    return _visible
