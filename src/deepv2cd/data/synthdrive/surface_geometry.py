"""Per-ray surface geometry for the textures: pixel footprints, box-face coordinates, colour mixing.

A texture filters its noise by the pixel footprint along its surface axes; these helpers give it
the footprint (from the camera rays of the hit points) and the face coordinates of box hits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scene import Scene


@dataclass
class Rays:
    """The camera rays of hit points, for pixel footprints.

    A ray is ``C + t d`` with ``d = R (x_n, y_n, 1)``; one pixel step moves ``d`` by ``ddu`` (u) or
    ``ddv`` (v). On a plane with normal ``n`` the hit point then moves by
    ``t (ddu - d (n . ddu) / (n . d))``.
    """

    d: np.ndarray  # [n, 3] float32
    t: np.ndarray  # [n] float32
    ddu: np.ndarray  # [3]
    ddv: np.ndarray  # [3]

    def take(self, sel: np.ndarray) -> Rays:
        return Rays(self.d[sel], self.t[sel], self.ddu, self.ddv)

    def dp(self, normal: np.ndarray):
        nd = (normal * self.d).sum(1)
        nd = np.where(np.abs(nd) < 1e-3, np.copysign(1e-3, nd), nd)
        out = []
        for dd in (self.ddu, self.ddv):
            k = (normal @ dd.astype(np.float32)) / nd
            out.append(np.clip(self.t[:, None] * (dd[None, :] - self.d * k[:, None]), -50.0, 50.0))
        return out

    @property
    def distance_per_pixel(self) -> np.ndarray:
        return self.t * np.linalg.norm(self.d, axis=1) * float(np.linalg.norm(self.ddu))


def _mix(base: np.ndarray, colour, amount: np.ndarray) -> np.ndarray:
    """Blend ``[n, 3]`` colours towards ``colour`` (``[3]`` or ``[n, 3]``) by ``amount [n]``."""
    return base + (np.asarray(colour, np.float32) - base) * amount[:, None].astype(np.float32)


def _footprint(dp, axis: np.ndarray, n: int) -> np.ndarray:
    """Metres of surface per pixel along the world direction(s) ``axis`` ([3] or [n, 3])."""
    if dp is None:
        return np.full(n, 1e-3, np.float32)
    dpdu, dpdv = dp
    if axis.ndim == 2:
        fu, fv = np.abs((dpdu * axis).sum(-1)), np.abs((dpdv * axis).sum(-1))
    else:
        fu, fv = np.abs(dpdu @ axis), np.abs(dpdv @ axis)
    return (fu + fv).astype(np.float32) + 1e-4


def _iso(f1, f2):
    """An isotropic footprint for noise from two axis footprints (a compromise: the geometric mean)."""
    return np.sqrt(f1 * f2) * 1.2


@dataclass
class _Face:
    """Hit points of one material on boxes, in box-local coordinates."""

    idx: np.ndarray  # indices into the hit arrays
    prim: np.ndarray  # [m] primitive
    local: np.ndarray  # [m, 3] box-local point
    axis: np.ndarray  # [m] face axis 0, 1, 2
    sign: np.ndarray  # [m] +-1
    normal: np.ndarray  # [m, 3] world normal
    u: np.ndarray  # face coordinates (m), see _face
    v: np.ndarray
    fu: np.ndarray  # footprints along u and v
    fv: np.ndarray


def _face(scene: Scene, idx, prim, P, tau, rays: Rays | None) -> _Face:
    f32 = np.float32
    c, s = np.cos(scene.yaw[prim]).astype(f32), np.sin(scene.yaw[prim]).astype(f32)
    rel = (P - (scene.center[prim] + tau * scene.velocity[prim])).astype(f32)
    lx = c * rel[:, 0] + s * rel[:, 1]
    ly = c * rel[:, 1] - s * rel[:, 0]
    lz = rel[:, 2]
    half = scene.half[prim].astype(f32)
    hx, hy, hz = half[:, 0], half[:, 1], half[:, 2]
    qx, qy, qz = np.abs(lx) / hx, np.abs(ly) / hy, np.abs(lz) / hz
    axis = np.where(qx >= qy, np.where(qx >= qz, 0, 2), np.where(qy >= qz, 1, 2))
    a0, a1, a2 = axis == 0, axis == 1, axis == 2
    sign = np.where(a0, np.sign(lx), np.where(a1, np.sign(ly), np.sign(lz))).astype(f32)
    zero = np.zeros_like(c)
    normal = np.stack([np.where(a0, c, np.where(a1, -s, zero)) * sign,
                       np.where(a0, s, np.where(a1, c, zero)) * sign,
                       np.where(a2, sign, zero)], 1)
    # Face coordinates: u horizontal along the face (local x on top faces), v up (local y on top),
    # both starting at the face's corner.
    u = np.where(a0, ly + hy, lx + hx)
    v = np.where(a2, ly + hy, lz + hz)
    if rays is None:
        fu = fv = np.full(len(idx), 1e-3, f32)
    else:
        footprints = []
        for dp in rays.dp(normal):
            ex = np.abs(c * dp[:, 0] + s * dp[:, 1])
            ey = np.abs(c * dp[:, 1] - s * dp[:, 0])
            footprints.append((ex, ey, np.abs(dp[:, 2])))
        (ux, uy, uz), (vx, vy, vz) = footprints
        fu = np.where(a0, uy + vy, ux + vx) + f32(1e-4)
        fv = np.where(a2, uy + vy, uz + vz) + f32(1e-4)
    return _Face(idx, prim, np.stack([lx, ly, lz], 1), axis, sign, normal, u, v, fu, fv)
