"""A random street scene: road layout, buildings, street furniture, cars, camera path and light.

The world frame is right-handed with ``x`` to the right of the road, ``y`` along the road (the
driving direction) and ``z`` up; the ground is ``z = 0``. The keyframe camera stands above
``y = 0``, so every pose has a small translation (text round trips keep their precision).
Time is counted in frames relative to the keyframe (``tau = 0``); velocities are in metres per frame
(the camera runs at 10 Hz, as KITTI's).

This module holds the scene's types and constants; :func:`~.scene_sampling.sample_scene` draws a
scene from a numpy ``Generator`` only.

Example:
    >>> import numpy as np
    >>> from deepv2cd.data.synthdrive.scene_sampling import sample_scene
    >>> scene = sample_scene(np.random.default_rng(0), frames=5)
    >>> scene.poses.shape, scene.key
    ((5, 4, 4), 2)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# --- materials ------------------------------------------------------------------------------------
GROUND, SIDEWALK, BUILDING, CAR_BODY, CAR_CABIN, CAR_UNDER, POLE, SIGN, TRUNK, FOLIAGE = range(10)
MATERIAL_NAMES = ("ground", "sidewalk", "building", "car_body", "car_cabin", "car_under", "pole", "sign",
                  "trunk", "foliage")
BOX, SPHERE = 0, 1
NUM_PARAMS = 12

CAMERA_HEIGHT = 1.65  # KITTI's camera height (m)
LIDAR_HEIGHT = 1.73  # KITTI's HDL-64 height (m)
LIDAR_BEHIND = 0.27  # the scanner sits this far behind the camera (m)
HFOV_DEG = 81.0  # KITTI's / Virtual KITTI 2's horizontal field of view

# Car colours (linear albedo) and names as Virtual KITTI 2's info.txt writes them.
CAR_COLOURS = {
    "White": (0.70, 0.70, 0.68), "Silver": (0.45, 0.46, 0.47), "Black": (0.035, 0.035, 0.04),
    "Red": (0.45, 0.04, 0.035), "Blue": (0.05, 0.10, 0.32), "Grey": (0.18, 0.18, 0.19),
    "Green": (0.06, 0.20, 0.09), "Brown": (0.22, 0.12, 0.06), "Yellow": (0.60, 0.45, 0.05),
}
CAR_MODELS = ("Sedan4Door", "Hatchback", "SUV", "Sedan2Door", "Hybrid", "MPV")
FACADE_COLOURS = np.array([
    (0.55, 0.50, 0.42), (0.62, 0.58, 0.52), (0.45, 0.45, 0.45), (0.60, 0.40, 0.30), (0.38, 0.20, 0.15),
    (0.70, 0.66, 0.58), (0.52, 0.45, 0.30), (0.30, 0.32, 0.35), (0.58, 0.52, 0.48), (0.45, 0.30, 0.22),
    (0.65, 0.60, 0.45), (0.40, 0.42, 0.38),
], dtype=np.float32)


@dataclass
class Road:
    """The main road along ``y`` and an optional crossing road; markings are painted on ``z = 0``."""

    lane_width: float
    n_forward: int
    n_backward: int
    curb_right: float  # x of the right curb (> 0)
    curb_left: float  # x of the left curb (< 0)
    edge_right: float  # x of the right edge line (lane / parking boundary)
    edge_left: float
    center_style: int  # 0 double yellow, 1 dashed white, 2 solid white
    dash: float  # dash length of the lane dividers (m)
    gap: float  # gap between dashes (m)
    phase: float
    marking_width: float
    asphalt: float  # base albedo
    asphalt_tint: tuple[float, float, float]
    terrain: tuple[float, float, float]  # ground colour beyond the sidewalks (alleys, gaps)
    cross_y: float | None  # centre of the crossing road, None = no intersection
    cross_width: float
    zebra: bool
    seed: float
    sidewalk_width_right: float = 3.0
    sidewalk_width_left: float = 3.0


@dataclass
class Light:
    """Per-clip lighting and camera response."""

    sun: np.ndarray  # [3] unit vector towards the sun (world)
    sun_colour: np.ndarray  # [3] irradiance of the sun
    ambient: np.ndarray  # [3] sky light from above
    sky_horizon: np.ndarray  # [3]
    sky_zenith: np.ndarray  # [3]
    clouds: float  # cloud cover in [0, 1]
    cloud_offset: float
    exposure: float
    gain: np.ndarray  # [3] white balance
    noise: float  # sensor noise std in 8-bit levels


@dataclass
class Track:
    """A car, as Virtual KITTI 2's ``info.txt`` and ``bbox.txt`` describe it."""

    track_id: int
    label: str  # "Car" or "Van"
    model: str
    colour: str
    moving: bool
    primitives: list[int] = field(default_factory=list)


@dataclass
class Scene:
    """Everything a clip is rendered from.

    Primitive arrays have one row per box or sphere. ``center`` is at the keyframe time; at frame
    ``tau`` a primitive is at ``center + tau * velocity``.
    """

    kind: np.ndarray  # [P] BOX or SPHERE
    material: np.ndarray  # [P]
    center: np.ndarray  # [P, 3]
    half: np.ndarray  # [P, 3] box half sizes (sphere: radius in column 0)
    yaw: np.ndarray  # [P] rotation about z (boxes)
    velocity: np.ndarray  # [P, 3] metres per frame
    track: np.ndarray  # [P] car track id, -1 = not a car
    params: np.ndarray  # [P, NUM_PARAMS] material parameters
    tracks: list[Track]
    road: Road
    light: Light
    poses: np.ndarray  # [T, 4, 4] world-to-camera, temporal order
    times: np.ndarray  # [T] tau of each frame
    key: int  # temporal index of the keyframe
    hfov_deg: float = HFOV_DEG
    # Building fronts for sun shadows: "right"/"left" rows [k, 4] (y0, y1, x_face, height) sorted by y0,
    # "end" row [k, 4] (x0, x1, y_face, height) sorted by x0.
    walls: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def num_primitives(self) -> int:
        return len(self.kind)


class _Builder:
    def __init__(self):
        self.rows: list[tuple] = []

    def box(self, material, center, half, yaw=0.0, velocity=(0.0, 0.0, 0.0), track=-1, params=()) -> int:
        p = np.zeros(NUM_PARAMS, np.float32)
        p[: len(params)] = params
        self.rows.append((BOX, material, center, half, yaw, velocity, track, p))
        return len(self.rows) - 1

    def sphere(self, material, center, radius, params=(), velocity=(0.0, 0.0, 0.0)) -> int:
        p = np.zeros(NUM_PARAMS, np.float32)
        p[: len(params)] = params
        self.rows.append((SPHERE, material, center, (radius, radius, radius), 0.0, velocity, -1, p))
        return len(self.rows) - 1

    def arrays(self):
        cols = list(zip(*self.rows))
        return (np.array(cols[0], np.int32), np.array(cols[1], np.int32), np.array(cols[2], np.float64),
                np.array(cols[3], np.float64), np.array(cols[4], np.float64), np.array(cols[5], np.float64),
                np.array(cols[6], np.int32), np.stack(cols[7]).astype(np.float32))


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


# Camera axes (x right, y down, z forward) in the world at zero yaw, pitch and roll.
_CAM_TO_WORLD0 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def camera_pose(position, yaw: float, pitch: float, roll: float) -> np.ndarray:
    """World-to-camera 4x4 of a camera at ``position`` heading along ``+y`` rotated by ``yaw``.

    ``pitch > 0`` looks up, ``roll`` turns the image clockwise.
    """
    r_wc = _rot_z(yaw) @ _CAM_TO_WORLD0 @ _rot_x(pitch) @ np.array(
        [[np.cos(roll), -np.sin(roll), 0.0], [np.sin(roll), np.cos(roll), 0.0], [0.0, 0.0, 1.0]])
    g = np.eye(4)
    g[:3, :3] = r_wc.T
    g[:3, 3] = -r_wc.T @ np.asarray(position, np.float64)
    return g
