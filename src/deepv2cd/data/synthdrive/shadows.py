"""Sun shadows: buildings on the street, and the cars' own shadows on the ground.

Buildings are approximated by their fronts: a point is shaded when the ray from it towards the sun
crosses a building front below its roof line. The rows along the road are looked up by where the
ray crosses them (``searchsorted``), so the cost is a few operations per pixel whatever the number
of buildings. Shadow edges get a penumbra that widens with the distance to the occluder (the sun's
half-degree disc), which keeps them free of aliasing. Buildings are static, so their shadows are
the same in every frame; a car's shadow moves with the car.
"""

from __future__ import annotations

import numpy as np

from .scene import CAR_BODY, Scene

_PENUMBRA = 0.0087  # the sun's angular diameter (radians): penumbra width per metre to the occluder


def _row(along: np.ndarray, across: np.ndarray, z: np.ndarray, l_along: float, l_across: float, l_z: float,
         table: np.ndarray) -> np.ndarray:
    """Shade of points from one row of fronts ``(lo, hi, face, height)`` standing across ``across``."""
    out = np.zeros(len(along), np.float32)
    if len(table) == 0 or abs(l_across) < 1e-3:
        return out
    lo, hi, face, height = table.T
    face_ref = float(np.median(face))
    s = (face_ref - across) / l_across
    for _ in range(2):  # find the front the ray crosses, then refine with that front's own plane
        cross = along + s * l_along
        i = np.clip(np.searchsorted(lo, cross, side="right") - 1, 0, len(lo) - 1)
        s = (face[i] - across) / l_across
    cross = along + s * l_along
    i = np.clip(np.searchsorted(lo, cross, side="right") - 1, 0, len(lo) - 1)
    pen = 0.03 + _PENUMBRA * np.abs(s)
    z_at = z + s * l_z
    below_roof = np.clip((height[i] - z_at) / pen + 0.5, 0.0, 1.0)
    within = np.clip((cross - lo[i]) / pen + 0.5, 0.0, 1.0) * np.clip((hi[i] - cross) / pen + 0.5, 0.0, 1.0)
    ahead = s > 0.05  # the front lies between the point and the sun (not the point's own facade)
    return (below_roof * within * ahead).astype(np.float32)


def building_shadow(scene: Scene, P: np.ndarray) -> np.ndarray:
    """``[n]`` in [0, 1]: how much of the sun the buildings hide from world points ``P [n, 3]``."""
    walls = scene.walls
    if not walls or len(P) == 0:
        return np.zeros(len(P), np.float32)
    lx, ly, lz = (float(v) for v in scene.light.sun)
    x, y, z = P[:, 0], P[:, 1], P[:, 2]
    shade = np.zeros(len(P), np.float32)
    if lx > 0:
        shade = np.maximum(shade, _row(y, x, z, ly, lx, lz, walls.get("right", np.zeros((0, 4)))))
    elif lx < 0:
        shade = np.maximum(shade, _row(y, x, z, ly, lx, lz, walls.get("left", np.zeros((0, 4)))))
    if ly > 0:
        shade = np.maximum(shade, _row(x, y, z, lx, ly, lz, walls.get("end", np.zeros((0, 4)))))
    return shade


def car_shadows(scene: Scene, P: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Contact darkening (ambient) and sun shadow of the cars on ground points ``P [n, 3]`` at ``tau``."""
    ao = np.zeros(len(P), np.float32)
    shadow = np.zeros(len(P), np.float32)
    sun = scene.light.sun
    shift = -sun[:2] / max(sun[2], 0.25) * 0.7  # a car's shadow falls away from the sun
    x, y = P[:, 0], P[:, 1]
    for track in scene.tracks:
        body = next(p for p in track.primitives if scene.material[p] == CAR_BODY)
        c = scene.center[body, :2] + tau * scene.velocity[body, :2]
        hl, hw = scene.half[body, 0], scene.half[body, 1]
        reach = hl + 2.5
        near = np.flatnonzero((np.abs(x - c[0]) < reach + abs(shift[0])) & (np.abs(y - c[1]) < reach + abs(shift[1])))
        if len(near) == 0:
            continue
        cs, sn = np.cos(scene.yaw[body]), np.sin(scene.yaw[body])
        for out, off, soft, strength in ((ao, (0.0, 0.0), 0.45, 0.6), (shadow, shift, 0.25, 1.0)):
            rx, ry = x[near] - c[0] - off[0], y[near] - c[1] - off[1]
            ex, ey = np.abs(cs * rx + sn * ry) - hl, np.abs(-sn * rx + cs * ry) - hw
            d = np.hypot(np.maximum(ex, 0), np.maximum(ey, 0))
            out[near] = np.maximum(out[near], (strength * np.exp(-(d / soft) ** 2)).astype(np.float32))
    return ao, shadow
