"""A simulated 64-beam lidar (KITTI's Velodyne HDL-64E), projected into the camera.

It reproduces where a real scan has no supervision:

- no return from sky, from glass (windows of buildings and cars) or beyond 80 m;
- the beams span +2 to -24.8 degrees only, so the upper parts of tall objects get none;
- the scanner sits 8 cm above and 27 cm behind the camera: points it sees but the camera does not
  (behind an occluding edge) are removed, and so is every point within a few pixels of a depth
  discontinuity, as the benchmark's filtered ground truth does;
- moving objects get fewer returns: the spinning scan meets them at another time than the camera
  (motion smear, points then fail the visibility check) and a share of their returns is dropped
  (dark paint, specular panels).

Every kept return carries the camera's dense depth at the pixel it lands on, so sparse and dense
ground truth agree exactly where both exist.
"""

from __future__ import annotations

import numpy as np

from .raycast import SKY_ID, BeamGrid, cast
from .scene import CAMERA_HEIGHT, LIDAR_BEHIND, LIDAR_HEIGHT, Scene
from .textures import surface

# HDL-64E: an upper block of 32 lasers at 1/3 degree spacing and a lower block at about 1/2 degree.
ELEVATIONS_DEG = np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.8, 32)])
MAX_RANGE = 80.0
MIN_AZIMUTH_STEP_DEG = 0.08  # the scanner's own horizontal resolution
TARGET_COVERAGE = 0.16  # share of the pixels below the horizon that the raw scan lands on
MOVING_DROP = 0.5  # share of returns from moving objects that are lost
SCAN_PERIOD_FRAMES = 1.0  # one revolution per camera frame (10 Hz)
VISIBILITY_TOLERANCE = 0.03  # relative depth agreement between the lidar point and the camera


def azimuth_step(intrinsics, size: tuple[int, int]) -> float:
    """Horizontal step (radians) giving about :data:`TARGET_COVERAGE` raw coverage at this size.

    At KITTI's resolution the real scanner's 0.08 degrees already hits about one pixel in ten below
    the horizon; at lower resolutions several beams fall into one image row, so the step is widened
    in proportion, which keeps the ground truth as sparse relative to the image as KITTI's.
    """
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    h = size[0]
    rows_below = max(h - 1 - cy, 1.0)
    lowest = -np.degrees(np.arctan(rows_below / fy))
    beams = np.count_nonzero((ELEVATIONS_DEG <= 0) & (ELEVATIONS_DEG >= lowest))
    beams_per_row = min(beams / rows_below, 1.0)
    pixel = 1.0 / fx
    return max(np.radians(MIN_AZIMUTH_STEP_DEG), pixel * beams_per_row / TARGET_COVERAGE)


def depth_edges(depth: np.ndarray, radius: int, threshold: float = 0.05) -> np.ndarray:
    """Pixels within ``radius`` of a depth discontinuity (``[H, W]`` bool).

    Inverse depth is affine in the pixel coordinates on any plane, so its second difference is zero
    on planar surfaces, even at grazing angles, and large across an occlusion edge. Sky counts as
    infinitely far.
    """
    inv = np.where(depth > 0, 1.0 / np.maximum(depth, 1e-6), 0.0)
    edge = np.zeros(depth.shape, bool)
    for axis in (0, 1):
        a = np.moveaxis(inv, axis, 0)
        second = np.abs(a[:-2] - 2 * a[1:-1] + a[2:])
        scale = np.maximum(np.maximum(a[:-2], a[1:-1]), a[2:])
        flag = second > threshold * np.maximum(scale, 1e-6)
        e = np.moveaxis(edge, axis, 0)
        e[1:-1] |= flag
    for _ in range(radius):
        grown = edge.copy()
        grown[1:] |= edge[:-1]
        grown[:-1] |= edge[1:]
        grown[:, 1:] |= edge[:, :-1]
        grown[:, :-1] |= edge[:, 1:]
        edge = grown
    return edge


def edge_radius(width: int) -> int:
    """"A few pixels": 2 at 320 pixels wide, 3 at KITTI's width."""
    return max(2, int(round(width / 400)))


def simulate_lidar(scene: Scene, pose: np.ndarray, tau: float, intrinsics, depth: np.ndarray,
                   glass: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Sparse lidar depth of one frame, ``[H, W]`` float32 metres, 0 = no return.

    Args:
        scene: the scene.
        pose: ``[4, 4]`` world-to-camera of the frame.
        tau: frame time.
        intrinsics: ``[4]``.
        depth: ``[H, W]`` the frame's dense depth (0 = sky).
        glass: ``[H, W]`` the frame's glass mask.
        rng: random drops.
    """
    h, w = depth.shape
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    r_cw = pose[:3, :3]
    r_wc = r_cw.T
    centre = -r_wc @ pose[:3, 3]
    origin = centre + r_wc @ np.array([0.0, -(LIDAR_HEIGHT - CAMERA_HEIGHT), -LIDAR_BEHIND])
    half_fov = np.arctan(max(cx + 1, w - cx) / fx) + np.radians(2.0)
    step = azimuth_step(intrinsics, (h, w))
    azimuths = np.arange(-half_fov, half_fov + step / 2, step)
    # Lasers fire at staggered azimuths (golden-ratio offsets), so returns do not line up in columns.
    offsets = (np.arange(len(ELEVATIONS_DEG)) * 0.618034) % 1.0 * step
    grid = BeamGrid(origin, r_cw, np.radians(ELEVATIONS_DEG), azimuths, offsets)
    rng_t, ids = cast(grid, scene, tau)

    ok = (ids != SKY_ID) & (rng_t <= MAX_RANGE)
    rows, cols = np.nonzero(ok)
    if len(rows) == 0:
        return np.zeros((h, w), np.float32)
    hit_ids = ids[rows, cols]
    d = np.stack([grid.dx[rows, cols], grid.dy[rows, cols], grid.dz[rows, cols]], 1).astype(np.float64)
    P = origin[None, :] + rng_t[rows, cols, None].astype(np.float64) * d
    keep = ~surface(scene, hit_ids, P, tau).glass

    # Moving cars: the beam at azimuth a sweeps past a / (2 pi) of a revolution after the camera fired.
    moving = np.zeros(len(hit_ids), bool)
    vel = np.zeros((len(hit_ids), 3))
    car = hit_ids >= 0
    if car.any():
        is_moving = np.zeros(scene.num_primitives, bool)
        for track in scene.tracks:
            is_moving[track.primitives] = track.moving
        moving[car] = is_moving[hit_ids[car]]
        vel[car] = scene.velocity[hit_ids[car]]
    lag = grid.ray_azimuths[rows, cols] / (2 * np.pi) * SCAN_PERIOD_FRAMES
    P = P + vel * lag[:, None]
    keep &= ~(moving & (rng.random(len(moving)) < MOVING_DROP))

    X = P[keep] @ r_cw.T + pose[:3, 3]
    z = X[:, 2]
    front = z > 0.5
    X, z = X[front], z[front]
    u = np.rint(fx * X[:, 0] / z + cx).astype(np.int64)
    v = np.rint(fy * X[:, 1] / z + cy).astype(np.int64)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    u, v, z = u[inside], v[inside], z[inside]
    dense = depth[v, u]
    edges = depth_edges(depth, edge_radius(w))
    good = ((dense > 0) & (dense <= MAX_RANGE) & ~glass[v, u] & ~edges[v, u]
            & (np.abs(dense - z) <= VISIBILITY_TOLERANCE * dense + 0.05))
    out = np.zeros((h, w), np.float32)
    out[v[good], u[good]] = dense[good]
    return out
