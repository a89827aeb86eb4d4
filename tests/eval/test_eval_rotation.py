"""A turn on the spot fitted to matched pixels, against closed forms and SciPy's Kabsch."""

import numpy as np
import pytest

from deepv2cd.eval.classical import rotation_deg
from deepv2cd.eval.rotation import rotation_between

Km = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])


def _axis_angle(axis, degrees: float) -> np.ndarray:
    k = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    S = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.radians(degrees)
    return np.eye(3) + np.sin(a) * S + (1 - np.cos(a)) * S @ S


def _scene(n: int = 400, seed: int = 0):
    rng = np.random.default_rng(seed)
    pixels = np.c_[rng.uniform(0, 640, n), rng.uniform(0, 480, n)]
    depth = rng.uniform(1.0, 5.0, n)
    return pixels, (np.c_[pixels, np.ones(n)] @ np.linalg.inv(Km).T) * depth[:, None]


def _project(points: np.ndarray) -> np.ndarray:
    q = points @ Km.T
    return q[:, :2] / q[:, 2:]


def test_a_turn_is_recovered_through_noise_and_outliers():
    rng = np.random.default_rng(1)
    p0, X = _scene()
    R = _axis_angle([0.3, 1.0, -0.2], 6.0)
    p1 = _project(X @ R.T) + rng.normal(0, 0.1, (len(p0), 2))
    moving = rng.random(len(p0)) < 0.25  # a quarter of the matches on something that moves
    p1[moving] += rng.uniform(5, 20, (moving.sum(), 2)) * rng.choice([-1, 1], (moving.sum(), 2))
    fit, errors = rotation_between(p0, p1, Km)
    turn = np.eye(4)
    turn[:3, :3] = fit
    truth = np.eye(4)
    truth[:3, :3] = R
    assert rotation_deg(truth, turn) < 0.02
    assert np.median(errors[~moving]) < 0.15 and np.min(errors[moving]) > 3.0
    # (fx, fy, cx, cy) is the same camera
    assert np.allclose(rotation_between(p0, p1, (500.0, 500.0, 320.0, 240.0))[0], fit)


def test_a_step_sideways_is_no_turn_on_the_spot():
    # 5 cm to the side before a scene 1-5 m away moves its pixels 5-25 px: a turn takes up the mean
    # of that parallax, not its spread over the depths (2.6 px left at the median), and the pair is
    # far from the half pixel under which predict takes a turn on the spot
    p0, X = _scene()
    _, errors = rotation_between(p0, _project(X - [0.05, 0.0, 0.0]), Km)
    assert np.median(errors) > 2.0


def test_unweighted_fit_is_scipys_kabsch():
    transform = pytest.importorskip("scipy.spatial.transform", reason="SciPy is in the lidar extra")
    rng = np.random.default_rng(2)
    p0, X = _scene(200, seed=3)
    p1 = _project(X @ _axis_angle([1.0, -0.5, 0.4], 9.0).T) + rng.normal(0, 0.5, (200, 2))
    fit, _ = rotation_between(p0, p1, Km, iterations=1)

    def rays(p):
        r = np.c_[p, np.ones(len(p))] @ np.linalg.inv(Km).T
        return r / np.linalg.norm(r, axis=1, keepdims=True)

    reference, _ = transform.Rotation.align_vectors(rays(p1), rays(p0))
    assert np.allclose(fit, reference.as_matrix(), atol=1e-10)


def test_bad_points_are_named():
    with pytest.raises(ValueError, match="at least 3"):
        rotation_between(np.zeros((2, 2)), np.zeros((2, 2)), Km)
    with pytest.raises(ValueError, match="as many"):
        rotation_between(np.zeros((5, 2)), np.zeros((4, 2)), Km)
