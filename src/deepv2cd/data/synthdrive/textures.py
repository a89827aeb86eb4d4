"""Surface appearance: albedo, glass and semantic class of hit points, per material.

Every texture is a function of the surface's own coordinates (world ground coordinates for the road,
face coordinates for buildings, the car's body frame for cars), so a point keeps its colour in every
frame, including points on moving cars. Each function receives the pixel footprint along its two
surface axes and filters accordingly (see :mod:`.noise`); the lidar asks the same functions with a
zero footprint for the exact glass mask.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .noise import band, cell_random, fbm2, fbm3, octave_weight, pulse
from .raycast import GROUND_ID
from .scene import (
    BUILDING,
    CAR_BODY,
    CAR_CABIN,
    CAR_UNDER,
    FOLIAGE,
    POLE,
    SIDEWALK,
    SIGN,
    TRUNK,
    Scene,
)
from .surface_geometry import Rays, _Face, _face, _footprint, _iso, _mix  # noqa: F401  (Rays: public here too)

# Virtual KITTI 2 classes (colors.txt) in its order.
CLASSES = (
    ("Terrain", (210, 0, 200)), ("Sky", (90, 200, 255)), ("Tree", (0, 199, 0)), ("Vegetation", (90, 240, 0)),
    ("Building", (140, 140, 140)), ("Road", (100, 60, 100)), ("GuardRail", (250, 100, 255)),
    ("TrafficSign", (255, 255, 0)), ("TrafficLight", (200, 200, 0)), ("Pole", (255, 130, 0)),
    ("Misc", (80, 80, 80)), ("Truck", (160, 60, 60)), ("Car", (255, 127, 80)), ("Van", (0, 139, 139)),
    ("Undefined", (0, 0, 0)),
)
CLASS_ID = {name: i for i, (name, _) in enumerate(CLASSES)}
_MATERIAL_CLASS = {SIDEWALK: "Road", BUILDING: "Building", POLE: "Pole", SIGN: "TrafficSign", TRUNK: "Tree",
                   FOLIAGE: "Tree", CAR_BODY: "Car", CAR_CABIN: "Car", CAR_UNDER: "Car"}

_GLASS = np.array([0.030, 0.038, 0.048], np.float32)
_WHITE_PAINT = np.array([0.78, 0.78, 0.76], np.float32)
_YELLOW_PAINT = np.array([0.72, 0.55, 0.10], np.float32)


@dataclass
class Surface:
    """Appearance of ``n`` hit points."""

    albedo: np.ndarray  # [n, 3] float32 linear
    normal: np.ndarray  # [n, 3] float32 world
    glass: np.ndarray  # [n] bool
    klass: np.ndarray  # [n] uint8 index into CLASSES


# --- the ground ------------------------------------------------------------------------------------


def _ground(scene: Scene, P: np.ndarray, rays: Rays | None):
    road = scene.road
    n = len(P)
    x, y = P[:, 0].astype(np.float32), P[:, 1].astype(np.float32)
    dp = None if rays is None else rays.dp(np.broadcast_to(np.array([0, 0, 1], np.float32), (n, 3)))
    fx = _footprint(dp, np.array([1.0, 0.0, 0.0], np.float32), n)
    fy = _footprint(dp, np.array([0.0, 1.0, 0.0], np.float32), n)
    fn = _iso(fx, fy)
    s = road.seed
    on_main = (x > road.curb_left) & (x < road.curb_right)
    if road.cross_y is not None:
        in_cross = np.abs(y - road.cross_y) < road.cross_width / 2
    else:
        in_cross = np.zeros(n, bool)
    on_road = on_main | in_cross

    tone = (1.0 + 0.9 * fbm2(x, y, fn, 6.0, 3, offset=s) + 0.7 * fbm2(x, y, fn, 1.2, 3, offset=s + 3)
            + 0.5 * fbm2(x, y, fn, 0.25, 2, offset=s + 6) + 0.45 * fbm2(x, y, fn, 0.06, 2, offset=s + 8))
    # Repaired patches: darker rectangles in some 3 m x 8 m cells.
    ci, cj = np.floor(x / 3.0), np.floor(y / 8.0)
    patch = (cell_random(ci, cj, 7) > 0.82) * band(x - ci * 3.0, 0.3, 2.6, fx) * band(y - cj * 8.0, 1.0, 6.5, fy)
    tone = tone * (1.0 - 0.28 * patch)
    asphalt = np.asarray(road.asphalt_tint, np.float32) * road.asphalt
    albedo = asphalt[None, :] * tone[:, None]

    # Markings, box-filtered across (fx) and along (fy) the road.
    mw = road.marking_width
    paint = np.zeros(n, np.float32)
    yellow = np.zeros(n, np.float32)
    period = road.dash + road.gap
    dashes = pulse(y + road.phase, period, road.dash, fy)
    if road.center_style == 0:
        yellow = band(x, -1.5 * mw, -0.5 * mw, fx) + band(x, 0.5 * mw, 1.5 * mw, fx)
    elif road.center_style == 1:
        paint += band(x, -mw / 2, mw / 2, fx) * dashes
    else:
        paint += band(x, -mw / 2, mw / 2, fx)
    if road.n_forward == 2:
        paint += band(x, road.lane_width - mw / 2, road.lane_width + mw / 2, fx) * dashes
    if road.n_backward == 2:
        paint += band(x, -road.lane_width - mw / 2, -road.lane_width + mw / 2, fx) * dashes
    paint += band(x, road.edge_right - mw, road.edge_right, fx) + band(x, road.edge_left, road.edge_left + mw, fx)
    if road.cross_y is not None:
        c0, c1 = road.cross_y - road.cross_width / 2, road.cross_y + road.cross_width / 2
        outside = 1.0 - band(y, c0, c1, fy)
        paint, yellow = paint * outside, yellow * outside
        if road.zebra:
            stripes = pulse(x + 0.25, 1.0, 0.5, fx) * band(x, road.curb_left + 0.3, road.curb_right - 0.3, fx)
            paint += stripes * (band(y, c0 - 4.0, c0 - 1.0, fy) + band(y, c1 + 1.0, c1 + 4.0, fy))
            paint += band(y, c0 - 5.2, c0 - 4.8, fy) * band(x, 0.2, road.edge_right, fx)
    wear = np.clip(0.85 + 0.5 * fbm2(x, y, fn, 1.5, 2, offset=s + 9), 0.4, 1.0)
    paint = np.clip(paint, 0, 1) * wear
    yellow = np.clip(yellow, 0, 1) * wear
    albedo = _mix(albedo, _WHITE_PAINT, paint)
    albedo = _mix(albedo, _YELLOW_PAINT, yellow)

    off = np.flatnonzero(~on_road)
    if len(off):
        soil = 1.0 + 0.6 * fbm2(x[off], y[off], fn[off], 2.5, 4, offset=s + 5)
        albedo[off] = np.asarray(road.terrain, np.float32)[None, :] * soil[:, None]
    klass = np.where(on_road, CLASS_ID["Road"], CLASS_ID["Terrain"]).astype(np.uint8)
    return albedo, klass


# --- boxes ----------------------------------------------------------------------------------------


def _building(scene: Scene, f: _Face):
    p = scene.params[f.prim]
    base = p[:, 0:3]
    style, bay, win_w, floor_h, win_h, gf_h, shop, trim, seed = (p[:, k] for k in range(3, 12))
    height = (2 * scene.half[f.prim, 2]).astype(np.float32)
    face_len = np.where(f.axis == 0, 2 * scene.half[f.prim, 1], 2 * scene.half[f.prim, 0]).astype(np.float32)
    u = f.u
    z = f.v
    fu, fv = f.fu, f.fv
    fn = _iso(fu, fv)
    # Wall: large-scale dirt and tone, then the style's pattern.
    tone = 1.0 + 0.8 * fbm2(u + seed, z, fn, 4.0, 3, offset=seed) + 0.45 * fbm2(u, z + seed, fn, 0.6, 3)
    wall = base * tone[:, None]
    b = np.flatnonzero(style == 1)
    if len(b):  # bricks, offset by half a brick every other row
        ub, zb, fub, fvb = u[b], z[b], fu[b], fv[b]
        row = np.floor(zb / 0.075)
        shift = (row % 2) * 0.125
        mortar = 1.0 - pulse(ub + shift, 0.25, 0.23, fub) * pulse(zb, 0.075, 0.063, fvb)
        vary = (cell_random(np.floor((ub + shift) / 0.25), row, 3) - 0.5) * octave_weight(0.25, fn[b])
        wall[b] = _mix(wall[b] * (1.0 + 0.35 * vary)[:, None], np.array([0.55, 0.54, 0.50], np.float32), 0.8 * mortar)
    pn = np.flatnonzero(style == 2)
    if len(pn):  # concrete panels
        up, zp, half_floor = u[pn], z[pn], floor_h[pn] / 2
        seam = 1.0 - pulse(up, 1.8, 1.77, fu[pn]) * pulse(zp, half_floor, half_floor - 0.03, fv[pn])
        vary = (cell_random(np.floor(up / 1.8), np.floor(zp / 1.5), 5) - 0.5) * octave_weight(1.5, fn[pn])
        wall[pn] = wall[pn] * ((1.0 + 0.3 * vary) * (1.0 - 0.5 * seam))[:, None]
    # Plinth, cornices at every floor and the roof line.
    trim_col = np.clip(base * trim[:, None], 0.02, 0.9)
    floors_above = z - gf_h
    cornice = pulse(floors_above + 0.15, floor_h, 0.3, fv) * (z > gf_h - 0.3)
    wall = _mix(wall, trim_col, 0.8 * cornice)
    wall = _mix(wall, base * 0.55, band(z, -1.0, 0.5, fv))
    wall = _mix(wall, trim_col, band(z, height - 0.5, height + 1.0, fv))

    # Windows on the upper floors, centred on the face.
    start = (np.mod(face_len, bay) + bay - win_w) / 2.0
    sill = (floor_h - win_h) * 0.55
    us = u - start
    zs = floors_above - sill
    upper = band(z, gf_h, height - 0.7, fv)
    win = pulse(us, bay, win_w, fu) * pulse(zs, floor_h, win_h, fv) * upper
    fw = 0.09
    frame = pulse(us + fw, bay, win_w + 2 * fw, fu) * pulse(zs + fw, floor_h, win_h + 2 * fw, fv) * upper
    frame = np.clip(frame - win, 0, 1)
    exact_win = (np.mod(us, bay) < win_w) & (np.mod(zs, floor_h) < win_h) & (z > gf_h) & (z < height - 0.7)
    # Ground floor: shop windows or doors.
    is_shop = shop > 0.5
    shop_win = pulse(u - bay * 0.12, bay, bay * 0.76, fu) * band(z, 0.55, gf_h - 0.6, fv) * is_shop
    exact_shop = (np.mod(u - bay * 0.12, bay) < bay * 0.76) & (z > 0.55) & (z < gf_h - 0.6) & is_shop
    door = pulse(u - bay * 0.3, 3 * bay, 1.2, fu) * band(z, 0.0, 2.2, fv) * ~is_shop
    albedo = _mix(wall, trim_col * 1.1, frame)
    albedo = _mix(albedo, np.array([0.12, 0.08, 0.05], np.float32), door)
    glass_amt = np.clip(win + shop_win, 0, 1)
    g = np.flatnonzero(glass_amt > 0)
    if len(g):
        # Each window pane has its own interior (curtains, lights): a strong, frame-stable cue.
        cell = cell_random(np.floor(us[g] / bay[g]), np.floor(zs[g] / floor_h[g]), 1) - 0.5
        cell = 0.5 + cell * octave_weight(bay[g], fn[g])
        glass_col = _GLASS[None, :] * (0.6 + 1.8 * cell)[:, None]
        glass_col += (cell > 0.78)[:, None] * np.array([0.21, 0.18, 0.13], np.float32)[None, :]  # curtains
        glass_col += (0.04 * fbm2(u[g], z[g], fn[g], 3.0, 2, offset=seed[g]))[:, None]
        albedo[g] = _mix(albedo[g], glass_col, glass_amt[g])
    top = f.axis == 2
    if top.any():
        t = np.flatnonzero(top)
        albedo[t] = base[t] * 0.35 * (1.0 + 0.5 * fbm2(f.u[t], f.v[t], fn[t], 1.0, 3))[:, None]
    glass = (exact_win | exact_shop) & ~top
    return albedo, glass


def _sidewalk(scene: Scene, f: _Face, P: np.ndarray):
    p = scene.params[f.prim]
    base, tile, seed = p[:, 0:3], p[:, 3], p[:, 11]
    top = f.axis == 2
    x, y = P[:, 0].astype(np.float32), P[:, 1].astype(np.float32)
    fx, fy = f.fu, f.fv  # on the top face u, v run along world x, y
    fn = _iso(fx, fy)
    t = tile.mean()
    grout = 1.0 - pulse(x, t, t - 0.015, fx) * pulse(y, t, t - 0.015, fy)
    vary = (cell_random(np.floor(x / t), np.floor(y / t), 11) - 0.5) * octave_weight(t, fn)
    tone = (1.0 + 0.35 * vary + 0.8 * fbm2(x, y, fn, 3.0, 4, offset=seed.mean())) * (1.0 - 0.45 * grout)
    paving = base * tone[:, None]
    curb = base * 1.25 * (1.0 + 0.2 * fbm2(f.u, f.v, fn, 0.6, 2))[:, None]
    return np.where(top[:, None], paving, curb), np.zeros(len(P), bool)


def _car(scene: Scene, f: _Face, part: int):
    p = scene.params[f.prim]
    paint, length, width, radius, seed = p[:, 0:3], p[:, 3], p[:, 4], p[:, 5], p[:, 6]
    z_lo, z_hi, offset = p[:, 7], p[:, 8], p[:, 9]
    lx, ly = f.local[:, 0], f.local[:, 1]
    cx = lx + offset  # along the car from its centre
    z = (f.local[:, 2] + scene.center[f.prim, 2]).astype(np.float32)  # height above the ground
    fu, fv = f.fu, f.fv
    fn = _iso(fu, fv)
    side = f.axis == 1
    front = (f.axis == 0) & (f.sign > 0)
    back = (f.axis == 0) & (f.sign < 0)
    top = f.axis == 2
    col = paint * (1.0 + 0.08 * fbm2(cx + seed, z + ly, fn, 1.0, 2))[:, None]
    glass = np.zeros(len(cx), bool)

    # Wheels: tyre discs with a rim, centred at +-(L/2 - 0.8) on both sides, on every side face.
    axle = length / 2 - np.minimum(0.85, length * 0.2)
    d = np.minimum(np.hypot(cx - axle, z - radius), np.hypot(cx + axle, z - radius))
    tyre = np.clip((radius - d) / np.maximum(fn, 1e-3) + 0.5, 0, 1) * side
    arch = np.clip((radius + 0.07 - d) / np.maximum(fn, 1e-3) + 0.5, 0, 1) * side
    rim = np.clip((radius * 0.58 - d) / np.maximum(fn, 1e-3) + 0.5, 0, 1) * side
    hub = np.clip((radius * 0.18 - d) / np.maximum(fn, 1e-3) + 0.5, 0, 1) * side

    if part == CAR_UNDER:
        albedo = np.full((len(cx), 3), 0.03, np.float32)
    elif part == CAR_BODY:
        albedo = col
        seam = (band(cx, -0.02 * length - 0.012, -0.02 * length + 0.012, fu)
                + band(cx, 0.22 * length - 0.012, 0.22 * length + 0.012, fu)) * side * (z > z_lo + 0.12)
        albedo = _mix(albedo, np.array([0.02, 0.02, 0.02], np.float32), 0.7 * seam)
        albedo = _mix(albedo, np.array([0.05, 0.05, 0.05], np.float32), band(z, 0, z_lo + 0.09, fv) * side)
        lamp_y = band(np.abs(ly), width / 2 - 0.42, width / 2 - 0.1, fu) * band(z, z_hi - 0.24, z_hi - 0.08, fv)
        albedo = _mix(albedo, np.array([0.85, 0.82, 0.70], np.float32), lamp_y * front)
        albedo = _mix(albedo, np.array([0.55, 0.03, 0.02], np.float32), lamp_y * back)
        grille = band(np.abs(ly), 0, width / 2 - 0.5, fu) * band(z, z_lo + 0.18, z_hi - 0.12, fv) * front
        albedo = _mix(albedo, np.array([0.04, 0.04, 0.045], np.float32), grille)
        plate = band(np.abs(ly), 0, 0.26, fu) * band(z, z_lo + 0.06, z_lo + 0.18, fv) * (front | back)
        albedo = _mix(albedo, np.array([0.8, 0.8, 0.75], np.float32), plate)
    else:  # cabin
        hl = (scene.half[f.prim, 0]).astype(np.float32)
        hw = (scene.half[f.prim, 1]).astype(np.float32)
        zl, zh = z_lo + 0.06, z_hi - 0.07
        side_glass = band(lx, -hl + 0.16, hl - 0.12, fu) * band(z, zl, zh, fv)
        side_glass *= 1.0 - band(lx, 0.08 * hl - 0.06, 0.08 * hl + 0.06, fu)
        end_glass = band(ly, -hw + 0.1, hw - 0.1, fu) * band(z, zl, zh, fv)
        amount = np.where(side, side_glass, np.where(top, 0.0, end_glass))
        exact = np.where(side,
                         (np.abs(lx - 0.02 * hl) < hl - 0.14) & (np.abs(lx - 0.08 * hl) > 0.06),
                         np.abs(ly) < hw - 0.1) & (z > zl) & (z < zh) & ~top
        glass_col = _GLASS[None, :] * (1.0 + 0.6 * fbm2(lx + seed, z, fn, 0.7, 2))[:, None]
        albedo = col * (1 - amount[:, None]) + glass_col * amount[:, None]
        glass = exact
    if part != CAR_CABIN:
        albedo = _mix(albedo, np.array([0.015, 0.015, 0.015], np.float32), arch * (part == CAR_BODY))
        albedo = _mix(albedo, np.array([0.025, 0.025, 0.025], np.float32), tyre)
        albedo = _mix(albedo, np.array([0.38, 0.38, 0.40], np.float32), rim)
        albedo = _mix(albedo, np.array([0.08, 0.08, 0.08], np.float32), hub)
    return albedo, glass


def _simple(scene: Scene, f: _Face, material: int):
    p = scene.params[f.prim]
    base = p[:, 0:3]
    fn = _iso(f.fu, f.fv)
    if material == TRUNK:
        tone = 1.0 + 0.6 * fbm2(f.u * 3.0, f.v * 0.6, fn * 3.0, 0.5, 3)
        return base * tone[:, None], np.zeros(len(f.u), bool)
    if material == SIGN:
        face = f.axis == 1
        border = 1.0 - band(f.u, 0.07, 2 * scene.half[f.prim, 0] - 0.07, f.fu) * band(
            f.v, 0.07, 2 * scene.half[f.prim, 2] - 0.07, f.fv)
        col = _mix(base, np.array([0.8, 0.8, 0.8], np.float32), border)
        sym = band(np.abs(f.u - scene.half[f.prim, 0]), 0, 0.06, f.fu) * band(
            f.v, 0.15, 2 * scene.half[f.prim, 2] - 0.15, f.fv)
        col = _mix(col, np.array([0.85, 0.85, 0.85], np.float32), sym)
        return np.where(face[:, None], col, np.full_like(col, 0.3)), np.zeros(len(f.u), bool)
    tone = 1.0 + 0.3 * fbm2(f.u, f.v, fn, 0.8, 2)
    return base * tone[:, None], np.zeros(len(f.u), bool)


def _foliage(scene: Scene, prim, P, tau, fp):
    p = scene.params[prim]
    rel = (P - scene.center[prim]).astype(np.float32)
    normal = rel / np.maximum(np.linalg.norm(rel, axis=1, keepdims=True), 1e-6)
    seed = p[:, 11]
    leaves = fbm3(rel[:, 0] + seed, rel[:, 1], rel[:, 2], fp, 0.9, 3)
    clusters = np.clip(0.5 + 1.6 * leaves, 0.15, 1.4)
    albedo = p[:, 0:3] * clusters[:, None] * (0.55 + 0.45 * np.clip(normal[:, 2:3] + 0.5, 0, 1))
    return albedo, normal


# --- dispatch -------------------------------------------------------------------------------------


def surface(scene: Scene, ids: np.ndarray, P: np.ndarray, tau: float, rays: Rays | None = None) -> Surface:
    """Appearance of hit points.

    Args:
        scene: the scene.
        ids: ``[n]`` primitive index or ``GROUND_ID`` (no sky).
        P: ``[n, 3]`` world hit points (float64).
        tau: frame time (moving primitives are where they are at ``tau``).
        rays: the camera rays of the points, for filtering; None gives the exact, unfiltered
            surface (what the lidar needs).
    """
    n = len(ids)
    albedo = np.zeros((n, 3), np.float32)
    normal = np.zeros((n, 3), np.float32)
    normal[:, 2] = 1.0
    glass = np.zeros(n, bool)
    klass = np.full(n, CLASS_ID["Undefined"], np.uint8)

    g = np.flatnonzero(ids == GROUND_ID)
    if len(g):
        albedo[g], klass[g] = _ground(scene, P[g], None if rays is None else rays.take(g))
    mat = np.full(n, -1, np.int64)
    mat[ids >= 0] = scene.material[ids[ids >= 0]]
    vans = np.array([t.label == "Van" for t in scene.tracks] + [False], bool)
    for m in np.unique(mat[mat >= 0]):
        sel = np.flatnonzero(mat == m)
        prim = ids[sel]
        sub = None if rays is None else rays.take(sel)
        if m == FOLIAGE:
            fp = np.full(len(sel), 1e-3, np.float32) if sub is None else sub.distance_per_pixel * 1.5
            albedo[sel], normal[sel] = _foliage(scene, prim, P[sel], tau, fp)
            klass[sel] = CLASS_ID["Tree"]
            continue
        f = _face(scene, sel, prim, P[sel], tau, sub)
        if m == BUILDING:
            a, gl = _building(scene, f)
        elif m == SIDEWALK:
            a, gl = _sidewalk(scene, f, P[sel])
        elif m in (CAR_BODY, CAR_CABIN, CAR_UNDER):
            a, gl = _car(scene, f, int(m))
        else:
            a, gl = _simple(scene, f, int(m))
        albedo[sel], normal[sel], glass[sel] = a, f.normal, gl
        if m in (CAR_BODY, CAR_CABIN, CAR_UNDER):
            klass[sel] = np.where(vans[scene.track[prim]], CLASS_ID["Van"], CLASS_ID["Car"])
        else:
            klass[sel] = CLASS_ID[_MATERIAL_CLASS[int(m)]]
    return Surface(np.clip(albedo, 0.0, 1.0), normal, glass, klass)
