"""Vectorised ray casting against the ground plane, yaw-rotated boxes and spheres.

Rays share one origin (a camera centre or the lidar) and are laid out on a 2D grid: image pixels,
or lidar beams x azimuths. Each primitive is first bounded on that grid through a pinhole at the
origin (its corners, clipped against a near plane, projected), so it is only intersected with the
rays that can reach it; primitives hidden behind what is already hit are skipped. That keeps a
100-primitive street at a few times the cost of one full-image pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scene import SPHERE, Scene

SKY_ID = -1
GROUND_ID = -2
NEAR = 0.05  # metres; hits closer than this are ignored

# Corner i has x, y, z signs from bits 0, 1, 2; edges join corners that differ in one bit.
_SIGNS = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], np.float64) * 2 - 1
_EDGES = np.array([(i, i | (1 << b)) for i in range(8) for b in range(3) if not i & (1 << b)])


def primitive_corners(scene: Scene, tau: float) -> np.ndarray:
    """``[P, 8, 3]`` world corners of every primitive (a sphere's bounding cube) at frame ``tau``."""
    c, s = np.cos(scene.yaw), np.sin(scene.yaw)
    local = _SIGNS[None] * scene.half[:, None, :]  # [P, 8, 3]
    wx = c[:, None] * local[..., 0] - s[:, None] * local[..., 1]
    wy = s[:, None] * local[..., 0] + c[:, None] * local[..., 1]
    corners = np.stack([wx, wy, local[..., 2]], axis=-1)
    sphere = scene.kind == SPHERE
    corners[sphere] = local[sphere]
    return corners + (scene.center + tau * scene.velocity)[:, None, :]


def pinhole_bounds(corners: np.ndarray, origin: np.ndarray, rot_cw: np.ndarray):
    """Bounds of each primitive on the normalised image plane of a pinhole at ``origin``.

    Args:
        corners: ``[P, 8, 3]`` world corners.
        origin: ``[3]`` pinhole centre (world).
        rot_cw: ``[3, 3]`` world-to-pinhole rotation (pinhole axes: x right, y down, z forward).

    Returns:
        ``(x_lo, x_hi, y_lo, y_hi, z_min)``, each ``[P]``: the box hull clipped to ``z >= NEAR`` and
        projected to ``(x/z, y/z)``; ``x_lo > x_hi`` where the primitive is entirely behind.
    """
    pc = (corners - origin) @ rot_cw.T  # [P, 8, 3]
    z = pc[..., 2]
    a, b = pc[:, _EDGES[:, 0]], pc[:, _EDGES[:, 1]]  # [P, 12, 3]
    za, zb = a[..., 2], b[..., 2]
    crossing = (za - NEAR) * (zb - NEAR) < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(crossing, (NEAR - za) / (zb - za), 0.0)
    clip = a + w[..., None] * (b - a)
    pts = np.concatenate([pc, clip], axis=1)  # [P, 20, 3]
    ok = np.concatenate([z >= NEAR, crossing], axis=1)
    zs = np.where(ok, np.maximum(pts[..., 2], NEAR), 1.0)
    xn, yn = pts[..., 0] / zs, pts[..., 1] / zs
    big = 1e9
    x_lo = np.where(ok, xn, big).min(1)
    x_hi = np.where(ok, xn, -big).max(1)
    y_lo = np.where(ok, yn, big).min(1)
    y_hi = np.where(ok, yn, -big).max(1)
    z_min = np.where(ok, pts[..., 2], big).min(1)
    return x_lo, x_hi, y_lo, y_hi, z_min


@dataclass
class RayGrid:
    """Rays from one origin on a 2D grid; ``t`` along a ray is ``origin + t * (dx, dy, dz)``.

    Attributes:
        origin: ``[3]`` world position.
        rot_cw: ``[3, 3]`` world-to-grid-frame rotation used for bounding (pinhole axes).
        dx, dy, dz: ``[h, w]`` float32 world ray directions.
    """

    origin: np.ndarray
    rot_cw: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    dz: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.dx.shape

    def slices(self, x_lo, x_hi, y_lo, y_hi) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError


class PixelGrid(RayGrid):
    """Camera rays through pixel centres, scaled so that ``t`` is the z-depth."""

    def __init__(self, pose: np.ndarray, intrinsics, height: int, width: int):
        fx, fy, cx, cy = (float(v) for v in intrinsics)
        r_cw = pose[:3, :3]
        origin = -r_cw.T @ pose[:3, 3]
        xn = ((np.arange(width) - cx) / fx).astype(np.float32)
        yn = ((np.arange(height) - cy) / fy).astype(np.float32)
        r = r_cw.T.astype(np.float32)  # camera-to-world
        dirs = [r[i, 0] * xn[None, :] + r[i, 1] * yn[:, None] + r[i, 2] for i in range(3)]
        super().__init__(origin, r_cw, *dirs)
        self.intrinsics = (fx, fy, cx, cy)

    def slices(self, x_lo, x_hi, y_lo, y_hi) -> np.ndarray:
        fx, fy, cx, cy = self.intrinsics
        h, w = self.shape
        c0 = np.clip(np.floor(fx * np.clip(x_lo, -1e6, 1e6) + cx), 0, w).astype(np.int64)
        c1 = np.clip(np.ceil(fx * np.clip(x_hi, -1e6, 1e6) + cx) + 1, 0, w).astype(np.int64)
        r0 = np.clip(np.floor(fy * np.clip(y_lo, -1e6, 1e6) + cy), 0, h).astype(np.int64)
        r1 = np.clip(np.ceil(fy * np.clip(y_hi, -1e6, 1e6) + cy) + 1, 0, h).astype(np.int64)
        return np.stack([r0, r1, c0, c1], axis=1)


class BeamGrid(RayGrid):
    """Unit lidar rays: rows are beams (elevations, descending), columns azimuths (ascending).

    Each beam may fire at its own azimuth offset (``offsets``, at most one azimuth step), as the
    lasers of a real scanner do; ``t`` is the range. The grid frame is a pinhole frame (x right,
    y down, z forward).
    """

    def __init__(self, origin: np.ndarray, rot_cw: np.ndarray, elevations: np.ndarray, azimuths: np.ndarray,
                 offsets: np.ndarray | None = None):
        offsets = np.zeros(len(elevations)) if offsets is None else np.asarray(offsets, np.float64)
        e, a = elevations[:, None], azimuths[None, :] + offsets[:, None]
        local = np.stack(np.broadcast_arrays(np.cos(e) * np.sin(a), -np.sin(e), np.cos(e) * np.cos(a)), 0)
        world = np.tensordot(rot_cw.T, local, axes=1).astype(np.float32)
        super().__init__(origin, rot_cw, world[0], world[1], world[2])
        self.elevations = elevations
        self.azimuths = azimuths
        self.margin = float(np.abs(offsets).max()) if len(offsets) else 0.0
        self.ray_azimuths = a

    def slices(self, x_lo, x_hi, y_lo, y_hi) -> np.ndarray:
        a_lo = np.arctan(np.clip(x_lo, -1e6, 1e6))
        a_hi = np.arctan(np.clip(x_hi, -1e6, 1e6))
        c_lo, c_hi = np.cos(a_lo), np.cos(a_hi)
        c_min = np.minimum(c_lo, c_hi)
        c_max = np.where((a_lo <= 0) & (a_hi >= 0), 1.0, np.maximum(c_lo, c_hi))
        cand = np.stack([-y_lo * c_min, -y_lo * c_max, -y_hi * c_min, -y_hi * c_max], 0)
        cand = np.clip(cand, -1e6, 1e6)
        e_lo, e_hi = np.arctan(cand.min(0)), np.arctan(cand.max(0))
        eps = 1e-6 + self.margin
        c0 = np.searchsorted(self.azimuths, a_lo - eps, side="left")
        c1 = np.searchsorted(self.azimuths, a_hi + eps, side="right")
        neg = -self.elevations  # ascending
        r0 = np.searchsorted(neg, -e_hi - 1e-6, side="left")
        r1 = np.searchsorted(neg, -e_lo + 1e-6, side="right")
        return np.stack([r0, r1, c0, c1], axis=1).astype(np.int64)


def cast(grid: RayGrid, scene: Scene, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit of every ray of ``grid`` with the scene at frame ``tau``.

    Returns:
        ``(t [h, w] float32, ids [h, w] int32)``: ray parameter of the hit (inf for sky) and the
        primitive index, ``GROUND_ID`` or ``SKY_ID``.
    """
    shape = grid.shape
    t = np.full(shape, np.inf, np.float32)
    ids = np.full(shape, SKY_ID, np.int32)
    ox, oy, oz = (float(v) for v in grid.origin)
    down = grid.dz < -1e-7
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = np.float32(-oz) / grid.dz
    t[down] = tg[down]
    ids[down] = GROUND_ID
    if scene.num_primitives == 0:
        return t, ids

    x_lo, x_hi, y_lo, y_hi, z_min = pinhole_bounds(primitive_corners(scene, tau), grid.origin, grid.rot_cw)
    rects = grid.slices(x_lo, x_hi, y_lo, y_hi)
    visible = (x_lo <= x_hi) & (rects[:, 0] < rects[:, 1]) & (rects[:, 2] < rects[:, 3])
    centers = scene.center + tau * scene.velocity
    for p in np.flatnonzero(visible)[np.argsort(z_min[visible], kind="stable")]:
        r0, r1, c0, c1 = rects[p]
        tt = t[r0:r1, c0:c1]
        if z_min[p] > tt.max():
            continue  # everything this primitive could cover is already nearer
        dx, dy, dz = grid.dx[r0:r1, c0:c1], grid.dy[r0:r1, c0:c1], grid.dz[r0:r1, c0:c1]
        rx, ry, rz = ox - centers[p, 0], oy - centers[p, 1], oz - centers[p, 2]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            if scene.kind[p] == SPHERE:
                r = scene.half[p, 0]
                b = dx * np.float32(rx) + dy * np.float32(ry) + dz * np.float32(rz)
                a = dx * dx + dy * dy + dz * dz
                cc = np.float32(rx * rx + ry * ry + rz * rz - r * r)
                disc = b * b - a * cc
                hit_t = (-b - np.sqrt(np.maximum(disc, 0))) / a
                hit = (disc > 0) & (hit_t > NEAR) & (hit_t < tt)
            else:
                c, s = np.cos(scene.yaw[p]), np.sin(scene.yaw[p])
                lx, ly = c * rx + s * ry, -s * rx + c * ry
                hx, hy, hz = scene.half[p]
                c32, s32 = np.float32(c), np.float32(s)
                ddx = c32 * dx + s32 * dy
                ddy = c32 * dy - s32 * dx
                ix, iy, iz = 1.0 / ddx, 1.0 / ddy, 1.0 / dz
                ax, bx = (np.float32(-hx - lx)) * ix, (np.float32(hx - lx)) * ix
                ay, by = (np.float32(-hy - ly)) * iy, (np.float32(hy - ly)) * iy
                az, bz = (np.float32(-hz - rz)) * iz, (np.float32(hz - rz)) * iz
                hit_t = np.maximum(np.maximum(np.minimum(ax, bx), np.minimum(ay, by)), np.minimum(az, bz))
                far = np.minimum(np.minimum(np.maximum(ax, bx), np.maximum(ay, by)), np.maximum(az, bz))
                hit = (hit_t <= far) & (hit_t > NEAR) & (hit_t < tt)
        np.copyto(tt, hit_t, where=hit)
        np.copyto(ids[r0:r1, c0:c1], np.int32(p), where=hit)
    return t, ids
