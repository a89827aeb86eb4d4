"""An RGB-D (structured-light, Kinect-like) depth sensor model for SynthRoom's dense depth.

What such a sensor returns differs from the true depth in ways a model trained on it must see:

- **holes** at depth discontinuities (the projector and the camera see different sides of an edge),
  on dark surfaces (too little of the pattern comes back), on glass, screens and polished metal,
  at grazing angles, closer than the minimum range and increasingly with distance;
- **noise growing with depth**: the sensor measures disparity, so a disparity error ``s`` becomes a
  depth error ``z^2 s / (f b)``, quadratic in depth, and disparities are quantised (1/8 pixel).

The numbers are a Kinect v1's: baseline 7.5 cm, focal length 580 pixels at 640 pixels wide, range
0.45-8 m, disparity noise about 0.08 pixels (with it the depth error at 3 m is about 2 cm, the
published figure).
"""

from __future__ import annotations

import numpy as np

from ..synthdrive.lidar import depth_edges

BASELINE = 0.075  # metres
FOCAL_640 = 580.0  # pixels at 640 wide
DISPARITY_NOISE = 0.08  # pixels
DISPARITY_STEP = 1.0 / 8.0  # pixels
MIN_RANGE = 0.45
MAX_RANGE = 8.0


def simulate_rgbd(depth: np.ndarray, luma: np.ndarray, incidence: np.ndarray, shiny: np.ndarray,
                  rng: np.random.Generator) -> np.ndarray:
    """The depth map a structured-light sensor returns (``[H, W]`` float32 metres, 0 = no return).

    Args:
        depth: ``[H, W]`` true z-depth (0 = none).
        luma: ``[H, W]`` surface albedo luminance in [0, 1].
        incidence: ``[H, W]`` |cos| of the angle between the view ray and the surface normal.
        shiny: ``[H, W]`` glass, screens, metal.
        rng: the random holes and the noise.

    Example:
        >>> z = np.full((4, 6), 2.0, np.float32)
        >>> out = simulate_rgbd(z, z * 0 + 0.5, z * 0 + 1, z < 0, np.random.default_rng(0))
        >>> bool(np.all(np.abs(out - 2.0) < 0.05))
        True
    """
    h, w = depth.shape
    valid = depth > 0
    hole = depth_edges(depth, radius=max(1, int(round(w / 320))), threshold=0.05)
    u = rng.random((5, h, w), dtype=np.float32)
    hole |= shiny & (u[0] < 0.9)
    hole |= (luma < 0.03) & (u[1] < 0.7)
    hole |= (incidence < 0.15) & (u[2] < 0.8)
    far = np.clip((depth - 0.75 * MAX_RANGE) / (0.25 * MAX_RANGE), 0.0, 1.0)
    hole |= (depth > MAX_RANGE) | (depth < MIN_RANGE) | (u[3] < far) | (u[4] < 0.005)
    fb = FOCAL_640 * BASELINE  # disparity in the sensor's own 640-wide pixels, whatever the image size
    disparity = fb / np.maximum(depth, 1e-3)
    disparity = disparity + rng.normal(0.0, DISPARITY_NOISE, depth.shape).astype(np.float32)
    disparity = np.maximum(np.round(disparity / DISPARITY_STEP) * DISPARITY_STEP, DISPARITY_STEP)
    out = (fb / disparity).astype(np.float32)
    return np.where(valid & ~hole, out, 0.0).astype(np.float32)
