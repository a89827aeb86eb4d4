"""Surface appearance of a room and its lighting.

As in SynthDrive, every texture is a function of the surface's own coordinates (box-face
coordinates, the floor's world coordinates, a sphere's local point) filtered by the pixel footprint,
so a point keeps its colour in every frame, on moving walkers and swinging doors too. Light comes
from point lamps under the ceiling (inverse-square falloff, Lambert), daylight through the windows
and an ambient term; windows and lamp fittings emit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..synthdrive.noise import band, cell_random, fbm2, fbm3, octave_weight, pulse
from ..synthdrive.raycast import GROUND_ID
from ..synthdrive.scene import SPHERE, Scene
from ..synthdrive.surface_geometry import Rays, _face, _footprint, _iso, _mix
from .scene import (
    BOOK,
    CEILING,
    CLOTH,
    DOOR,
    FABRIC,
    LAMP,
    METAL,
    OPENING,
    PAINTED,
    PICTURE,
    PLANT,
    PLASTIC,
    RUG,
    SCREEN,
    SHINY,
    SKIN,
    WALL,
    WALL_THICKNESS,
    WINDOW,
    WOOD,
    RoomLight,
)

_F32 = np.float32


@dataclass
class RoomSurface:
    """Per hit point: ``albedo [n, 3]``, world ``normal [n, 3]``, ``emission [n, 3]`` (radiance of
    light sources, else 0) and ``shiny [n]`` (glass, screens, metal: an active depth sensor misses them)."""

    albedo: np.ndarray
    normal: np.ndarray
    emission: np.ndarray
    shiny: np.ndarray


def _floor(params: np.ndarray, P: np.ndarray, rays: Rays | None) -> np.ndarray:
    style, base, scale, seed, axis, length = int(params[0]), params[1:4], float(params[4]), float(params[5]), \
        int(params[6]), float(params[7])
    n = len(P)
    x, y = P[:, 0].astype(_F32), P[:, 1].astype(_F32)
    if axis:
        x, y = y, x
    dp = None if rays is None else rays.dp(np.tile(np.array([0, 0, 1], _F32), (n, 1)))
    fx = _footprint(dp, np.array([0, 1, 0] if axis else [1, 0, 0], _F32), n)
    fy = _footprint(dp, np.array([1, 0, 0] if axis else [0, 1, 0], _F32), n)
    fn = _iso(fx, fy)
    if style == 0:  # planks: a row every ``scale`` metres across, staggered joints along
        row = np.floor(x / scale)
        shift = cell_random(row, row * 0 + 7, 3) * length * 4
        plank = np.floor((y + shift) / (length * 4))
        tone = 0.7 + 0.6 * cell_random(row, plank, 5)
        grain = fbm2(x * 8.0, y * 0.5, np.maximum(fx * 8.0, fy * 0.5), 0.4, 4, offset=seed)
        gap = 1.0 - 0.5 * pulse(x, scale, 0.006, fx) - 0.5 * pulse(y + shift, length * 4, 0.006, fy)
        return base[None, :] * ((tone + 0.35 * grain) * gap)[:, None]
    if style == 1:  # tiles with grout
        s = scale * 2.4
        tone = 0.85 + 0.3 * cell_random(np.floor(x / s), np.floor(y / s), 11)
        grout = 1.0 - 0.45 * np.maximum(pulse(x, s, 0.008, fx), pulse(y, s, 0.008, fy))
        spots = fbm2(x, y, fn, 0.15, 3, offset=seed)
        return (base[None, :] * 0.5 + 0.35) * ((tone + 0.15 * spots) * grout)[:, None]
    if style == 2:  # carpet: fine fibres over a soft mottle
        t = 1.0 + 0.25 * fbm2(x, y, fn, 0.5, 3, offset=seed) + 0.25 * fbm2(x, y, fn, 0.02, 2, offset=seed + 3)
        return base[None, :] * 0.8 * t[:, None]
    t = 1.0 + 0.3 * fbm2(x, y, fn, 0.8, 5, offset=seed)  # linoleum / concrete
    return (base[None, :] * 0.6 + 0.15) * t[:, None]


def _box_albedo(material: int, p: np.ndarray, f, half: np.ndarray):
    """Albedo (and emission) of box hits of one material; ``p`` the primitives' parameters."""
    base, variant, scale, seed = p[:, 0:3], p[:, 3], p[:, 4], p[:, 5]
    fn = _iso(f.fu, f.fv)
    u, v = f.u, f.v
    n = len(u)
    emission = None
    if material == WALL:
        t = 1.0 + scale * 1.5 * fbm2(u, v, fn, 0.7, 5, offset=seed)
        col = base * t[:, None]
        stripes = pulse(u, np.maximum(p[:, 9], 0.05), np.maximum(p[:, 9], 0.05) * 0.5, f.fu)
        col = np.where((variant == 1)[:, None], _mix(col, p[:, 6:9], 0.35 * stripes), col)
        grid = np.maximum(pulse(u, 0.6, 0.01, f.fu), pulse(v, 0.3, 0.01, f.fv))
        col = np.where((variant == 2)[:, None], col * (1.0 - 0.4 * grid)[:, None], col)
        height = v - WALL_THICKNESS  # a wall box reaches one wall thickness under the floor
        skirting = band(height, 0.0, 0.09, f.fv)
        return _mix(col, np.array([0.75, 0.74, 0.7], _F32), skirting), emission
    if material in (CEILING, OPENING, METAL, SCREEN, LAMP):
        t = 1.0 + 0.6 * scale[:, None] * fbm2(u, v, fn, 0.5, 4, offset=seed)[:, None]
        if material == LAMP:
            return np.full((n, 3), 0.8, _F32), base
        if material == SCREEN:  # a dark glass pane with a faint sheen
            return base + 0.02 * fbm2(u, v, fn, 0.3, 2)[:, None], emission
        return base * t, emission
    if material == WOOD:
        grain = fbm2(u * 0.3, v * 6.0, np.maximum(f.fu * 0.3, f.fv * 6.0), 0.3, 4, offset=seed)
        rings = fbm2(u, v, fn, 0.08, 2, offset=seed + 1)
        return base * (1.0 + 0.4 * grain + 0.12 * rings)[:, None], emission
    if material in (PAINTED, DOOR):
        t = 1.0 + 0.12 * fbm2(u, v, fn, 0.4, 4, offset=seed)
        col = base * t[:, None]
        side = f.axis != 2
        if material == DOOR:  # two recessed panels on each face
            w, h = 2 * half[:, 0], 2 * half[:, 2]
            lines = (band(u, 0.12, 0.14, f.fu) + band(u, w - 0.14, w - 0.12, f.fu)) * band(v, 0.15, h - 0.15, f.fv) + \
                band(v, 0.15, 0.17, f.fv) + band(v, h * 0.55, h * 0.55 + 0.02, f.fv) + band(v, h - 0.17, h - 0.15, f.fv)
            knob = band(u, w - 0.12, w - 0.06, f.fu) * band(v, h * 0.47, h * 0.5, f.fv)
            col = col * (1.0 - 0.35 * np.clip(lines, 0, 1) * side)[:, None]
            return _mix(col, np.array([0.6, 0.55, 0.4], _F32), knob * side), emission
        drawers = pulse(v, np.maximum(scale, 0.05), 0.012, f.fv) * side * (variant == 1)
        tape = band(u - half[:, 0], -0.03, 0.03, f.fu) * (f.axis == 2) * (variant == 2)
        col = col * (1.0 - 0.5 * drawers)[:, None]
        return _mix(col, np.array([0.7, 0.62, 0.45], _F32), tape), emission
    if material in (FABRIC, CLOTH, SKIN):
        t = 1.0 + 0.3 * fbm2(u, v, fn, np.float32(0.35), 4, offset=seed) + 0.1 * fbm2(u, v, fn, 0.03, 2)
        col = base * t[:, None]
        checks = (pulse(u, np.maximum(scale, 0.05), np.maximum(scale, 0.05) * 0.5, f.fu) *
                  pulse(v, np.maximum(scale, 0.05), np.maximum(scale, 0.05) * 0.5, f.fv))
        return np.where((variant == 2)[:, None], _mix(col, p[:, 6:9], 0.6 * checks), col), emission
    if material == BOOK:  # spines of varied colour and width along u
        width = np.maximum(scale, 0.015)
        i = np.floor(u / width)
        w = octave_weight(width, f.fu)[:, None]
        hue = np.stack([cell_random(i, seed.astype(np.int64), s) for s in (1, 2, 3)], 1)
        spine = base * (0.3 + 1.4 * hue)
        col = w * spine + (1 - w) * base * 1.0
        label = band(v, 2 * half[:, 2] * 0.7, 2 * half[:, 2] * 0.78, f.fv) * (f.axis != 2)
        gaps = pulse(u, width, 0.003, f.fu) * (f.axis != 2)
        col = _mix(col, np.array([0.85, 0.8, 0.6], _F32), 0.7 * label)
        return col * (1.0 - 0.6 * gaps)[:, None], emission
    if material == PICTURE:
        front = f.axis == 1
        w, h = 2 * half[:, 0], 2 * half[:, 2]
        inner = band(u, 0.03, w - 0.03, f.fu) * band(v, 0.03, h - 0.03, f.fv)
        m = 0.5 + fbm2(u, v, fn, np.float32(0.25), 4, offset=seed)
        art = _mix(p[:, 6:9], p[:, 9:12], np.clip(m, 0, 1))
        blocks = cell_random(np.floor(u / np.maximum(scale, 0.05)), np.floor(v / np.maximum(scale, 0.05)),
                             seed.astype(np.int64))
        art = np.where((variant == 1)[:, None], _mix(p[:, 6:9], p[:, 9:12], blocks), art)
        sky = np.clip((v / np.maximum(h, 1e-3) - 0.4) * 3.0, 0, 1)
        land = _mix(p[:, 9:12] * (0.8 + 0.6 * m[:, None]), np.array([0.5, 0.6, 0.8], _F32), sky)
        art = np.where((variant == 2)[:, None], land, art)
        col = _mix(base * 0.5, art, inner * front)
        return col, emission
    if material == WINDOW:  # the view outside: sky over greenery
        h = 2 * half[:, 2]
        horizon = np.clip((v / np.maximum(h, 1e-3) - variant) * 8.0, 0, 1)
        trees = 0.7 + 0.8 * fbm2(u, v, fn, 0.5, 4, offset=seed)
        outside = _mix(p[:, 6:9] * trees[:, None], base * (1.0 + 0.1 * fbm2(u, v, fn, 1.5, 2))[:, None], horizon)
        return np.full((n, 3), 0.5, _F32), outside.astype(_F32)
    if material == RUG:
        a = np.maximum(scale, 0.05)
        stripes = pulse(u, a, a * 0.5, f.fu)
        border = 1.0 - band(u, 0.1, 2 * half[:, 0] - 0.1, f.fu) * band(v, 0.1, 2 * half[:, 1] - 0.1, f.fv)
        checks = stripes * pulse(v, a, a * 0.5, f.fv)
        amount = np.where(variant == 0, stripes, np.where(variant == 1, border, checks))
        t = 1.0 + 0.3 * fbm2(u, v, fn, 0.05, 2, offset=seed)
        return _mix(base, p[:, 6:9], amount) * t[:, None], emission
    # PLASTIC and anything else: a colour with a soft mottle, balls with a stripe
    t = 1.0 + 0.15 * fbm2(u, v, fn, 0.2, 3, offset=seed)
    return base * t[:, None], emission


def room_surface(snap: Scene, floor: np.ndarray, ids: np.ndarray, P: np.ndarray, rays: Rays | None) -> RoomSurface:
    """Appearance of hit points of a room snapshot (``ids``: primitive index or ``GROUND_ID``)."""
    n = len(ids)
    albedo = np.zeros((n, 3), _F32)
    normal = np.zeros((n, 3), _F32)
    normal[:, 2] = 1.0
    emission = np.zeros((n, 3), _F32)
    shiny = np.zeros(n, bool)
    g = np.flatnonzero(ids == GROUND_ID)
    if len(g):
        albedo[g] = _floor(floor, P[g], None if rays is None else rays.take(g))
    spheres = np.flatnonzero((ids >= 0) & (snap.kind[np.maximum(ids, 0)] == SPHERE))
    if len(spheres):
        prim = ids[spheres]
        rel = (P[spheres] - snap.center[prim]).astype(_F32)
        nrm = rel / np.maximum(np.linalg.norm(rel, axis=1, keepdims=True), 1e-6)
        fp = np.full(len(spheres), 1e-3, _F32) if rays is None else rays.take(spheres).distance_per_pixel * 1.5
        p = snap.params[prim]
        leaves = snap.material[prim] == PLANT
        wl = np.where(leaves, 0.12, 0.3).astype(_F32)
        m = fbm3(rel[:, 0] + p[:, 5], rel[:, 1], rel[:, 2], fp, 0.12, 3)
        t = np.where(leaves, np.clip(0.5 + 1.8 * m, 0.15, 1.5), 1.0 + 0.3 * m * wl / 0.3)
        stripe = (snap.material[prim] == PLASTIC) & (p[:, 3] == 1)
        height = np.abs(rel[:, 2]) / np.maximum(snap.half[prim, 0], 1e-3)
        t = np.where(stripe, t * (0.55 + 0.45 * band(height, 0.0, 0.3, fp)), t)
        albedo[spheres], normal[spheres] = p[:, 0:3] * t[:, None], nrm
    boxes = np.flatnonzero((ids >= 0) & (snap.kind[np.maximum(ids, 0)] != SPHERE))
    mat = snap.material[ids[boxes]] if len(boxes) else np.zeros(0, np.int64)
    for m in np.unique(mat):
        sel = boxes[mat == m]
        prim = ids[sel]
        f = _face(snap, sel, prim, P[sel], 0.0, None if rays is None else rays.take(sel))
        a, e = _box_albedo(int(m), snap.params[prim], f, snap.half[prim].astype(_F32))
        albedo[sel], normal[sel] = a, f.normal
        if e is not None:
            emission[sel] = e
        if int(m) in SHINY:
            shiny[sel] = True
    return RoomSurface(np.clip(albedo, 0.0, 1.0), normal, emission, shiny)


def shade(surf: RoomSurface, P: np.ndarray, light: RoomLight) -> np.ndarray:
    """Linear radiance ``[n, 3]``: lamps (inverse square, Lambert), daylight, ambient, emission."""
    n = surf.normal
    irradiance = light.ambient[None, :] * (0.8 + 0.2 * np.abs(n[:, 2:3]))
    for pos, colour in zip(light.lamps, light.lamp_colour):
        d = (pos[None, :] - P).astype(_F32)
        r2 = (d * d).sum(1)
        cos = np.clip((n * d).sum(1) / np.sqrt(np.maximum(r2, 1e-6)), 0.0, 1.0)
        irradiance = irradiance + colour[None, :] * (cos / (r2 + 0.3))[:, None]
    if np.any(light.window_colour > 0):
        cos = np.clip(-(n @ light.window_dir), 0.0, 1.0)
        irradiance = irradiance + light.window_colour[None, :] * cos[:, None]
    emissive = np.any(surf.emission > 0, axis=1)
    return np.where(emissive[:, None], surf.emission, surf.albedo * irradiance).astype(_F32)


__all__ = ["RoomSurface", "room_surface", "shade"]
