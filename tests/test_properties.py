"""Property tests (hypothesis): geometry identities on random inputs, and predict on random clips.

Few examples per property (CI time); each property is an exact identity or a contract of the API.
"""

import math

import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from deepv2cd.geometry import backproject, pixel_grid, project, se3_exp, se3_log, warp
from deepv2cd.models import DeepV2cD, ModelConfig

FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
finite = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False)


@st.composite
def tangents(draw):
    v = [draw(st.floats(-5.0, 5.0)) for _ in range(3)]
    axis = torch.tensor([draw(finite) for _ in range(3)], dtype=torch.float64)
    angle = draw(st.floats(0.0, math.pi - 0.1))
    w = axis / axis.norm() * angle if axis.norm() > 1e-3 else torch.zeros(3, dtype=torch.float64)
    return torch.cat([torch.tensor(v, dtype=torch.float64), w])


@st.composite
def intrinsics(draw, height, width):
    f = draw(st.floats(0.4, 2.0)) * width
    return torch.tensor([[f, f * draw(st.floats(0.9, 1.1)), draw(st.floats(0.3, 0.7)) * (width - 1),
                          draw(st.floats(0.3, 0.7)) * (height - 1)]], dtype=torch.float64)


@FAST
@given(tangents())
def test_se3_log_inverts_exp(xi):
    assert torch.allclose(se3_log(se3_exp(xi)), xi, atol=1e-8)
    T = se3_exp(xi)
    assert torch.allclose(T[:3, :3] @ T[:3, :3].T, torch.eye(3, dtype=torch.float64), atol=1e-10)


@FAST
@given(st.data(), st.integers(2, 9), st.integers(2, 9))
def test_project_inverts_backproject(data, height, width):
    K = data.draw(intrinsics(height, width))
    depth = torch.rand(1, height, width, dtype=torch.float64) * 50 + 0.5
    uv = project(backproject(depth, K), K)
    assert torch.allclose(uv[0], pixel_grid(height, width, dtype=torch.float64), atol=1e-9)


@FAST
@given(st.data(), st.integers(3, 9), st.integers(3, 9))
def test_warp_with_the_identity_pose_is_the_identity(data, height, width):
    K = data.draw(intrinsics(height, width))
    image = torch.rand(1, 3, height, width, dtype=torch.float64)
    depth = torch.rand(1, height, width, dtype=torch.float64) * 20 + 1
    warped, valid = warp(image, depth, torch.eye(4, dtype=torch.float64)[None], K)
    assert valid.all()
    assert torch.allclose(warped, image, atol=1e-9)


_MODEL = None


def _model():
    global _MODEL
    if _MODEL is None:
        torch.manual_seed(0)
        _MODEL = DeepV2cD(ModelConfig.preset("cpu").replace(height=32, width=64)).eval()
    return _MODEL


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data(), st.integers(1, 3), st.integers(1, 4), st.integers(2, 4), st.sampled_from(["fp32", "bf16"]))
def test_predict_on_random_clips_is_finite(data, h_units, w_units, frames, precision):
    model = _model()
    m = model.config.size_multiple
    height, width = m * h_units, m * w_units
    K = data.draw(intrinsics(height, width)).float()
    images = torch.rand(frames, 3, height, width) * 255
    pred = model.predict(images, K[0], iterations=1, resize=False, precision=precision)
    assert pred.depth.shape == (1, height, width) and pred.poses.shape == (1, frames, 4, 4)
    cfg = model.config
    for x in (pred.depth, pred.sigma, pred.entropy, pred.poses):
        assert torch.isfinite(x).all()
    assert (pred.depth >= cfg.min_depth - 1e-3).all() and (pred.depth <= cfg.max_depth + 1e-3).all()
    assert torch.allclose(pred.poses[0, 0], torch.eye(4), atol=1e-6)
