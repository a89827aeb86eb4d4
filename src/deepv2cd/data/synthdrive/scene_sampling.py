"""Sampling a SynthDrive scene: the road, the light, the buildings and cars along it, the camera path.

Every draw comes from the generator passed in, so a scene is a pure function of its seed.
"""

from __future__ import annotations

import numpy as np

from .scene import (
    BUILDING,
    CAMERA_HEIGHT,
    CAR_BODY,
    CAR_CABIN,
    CAR_COLOURS,
    CAR_MODELS,
    CAR_UNDER,
    FACADE_COLOURS,
    FOLIAGE,
    POLE,
    SIDEWALK,
    SIGN,
    TRUNK,
    Light,
    Road,
    Scene,
    Track,
    _Builder,
    camera_pose,
)


def _sample_road(rng: np.random.Generator) -> Road:
    lane = rng.uniform(3.0, 3.6)
    n_fwd = int(rng.choice([1, 2], p=[0.55, 0.45]))
    n_back = int(rng.choice([1, 2], p=[0.6, 0.4]))
    park_r = 2.2 if rng.random() < 0.75 else rng.uniform(0.3, 0.6)
    park_l = 2.2 if rng.random() < 0.6 else rng.uniform(0.3, 0.6)
    edge_r, edge_l = n_fwd * lane, -n_back * lane
    cross = rng.random() < 0.45
    a = rng.uniform(0.13, 0.24)
    tint = tuple(float(v) for v in (1.0 + rng.uniform(-0.04, 0.04, 3)))
    terrain = [(0.25, 0.28, 0.14), (0.30, 0.27, 0.22), (0.22, 0.30, 0.12), (0.33, 0.32, 0.30)]
    return Road(
        lane_width=lane, n_forward=n_fwd, n_backward=n_back, curb_right=edge_r + park_r,
        curb_left=edge_l - park_l, edge_right=edge_r, edge_left=edge_l,
        center_style=int(rng.choice(3, p=[0.4, 0.35, 0.25])), dash=float(rng.choice([3.0, 4.5])),
        gap=float(rng.uniform(5.0, 8.0)), phase=rng.uniform(0, 20), marking_width=rng.uniform(0.12, 0.17),
        asphalt=a, asphalt_tint=tint, terrain=terrain[rng.integers(len(terrain))],
        cross_y=rng.uniform(14.0, 50.0) if cross else None, cross_width=rng.uniform(8.0, 13.0),
        zebra=bool(rng.random() < 0.7), seed=float(rng.uniform(0, 200)),
        sidewalk_width_right=rng.uniform(2.0, 4.5), sidewalk_width_left=rng.uniform(2.0, 4.5),
    )


def _sample_light(rng: np.random.Generator) -> Light:
    overcast = rng.random() < 0.25
    elev = np.radians(rng.uniform(15, 65))
    azim = rng.uniform(0, 2 * np.pi)
    sun = np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)])
    warm = rng.uniform(0.0, 1.0) * (1.0 - np.sin(elev))  # low sun is warmer
    sun_colour = np.array([1.0, 0.93 - 0.1 * warm, 0.85 - 0.25 * warm]) * rng.uniform(0.8, 1.15)
    ambient = np.array([0.55, 0.62, 0.75]) * rng.uniform(0.45, 0.7)
    horizon = np.array([0.78, 0.84, 0.92]) * rng.uniform(0.85, 1.05)
    zenith = np.array([0.28, 0.45, 0.80]) * rng.uniform(0.8, 1.1)
    clouds = rng.uniform(0.0, 0.6)
    if overcast:
        sun_colour = sun_colour * 0.25
        ambient = np.array([0.75, 0.77, 0.80]) * rng.uniform(0.85, 1.1)
        horizon = np.array([0.80, 0.81, 0.83]) * rng.uniform(0.8, 1.0)
        zenith = horizon * 0.85
        clouds = rng.uniform(0.6, 1.0)
    return Light(sun=sun, sun_colour=sun_colour, ambient=ambient, sky_horizon=horizon, sky_zenith=zenith,
                 clouds=clouds, cloud_offset=rng.uniform(0, 100), exposure=rng.uniform(0.85, 1.2),
                 gain=1.0 + rng.uniform(-0.06, 0.06, 3), noise=rng.uniform(0.5, 3.0))


def _add_building(b: _Builder, rng, x_face: float, side: int, y0: float, y1: float, height: float,
                  depth: float = 12.0, walls: list | None = None) -> None:
    """A block whose facade is the plane ``x = x_face``, spanning ``[y0, y1]``; side +1 = right."""
    if walls is not None:
        walls.append((y0, y1, x_face, height))
    cx = x_face + side * depth / 2
    col = FACADE_COLOURS[rng.integers(len(FACADE_COLOURS))] * rng.uniform(0.85, 1.15, 3)
    bay = rng.uniform(2.2, 4.0)
    params = (*np.clip(col, 0.03, 0.9), float(rng.choice(3, p=[0.45, 0.35, 0.2])), bay,
              bay * rng.uniform(0.35, 0.6), rng.uniform(2.8, 3.5), rng.uniform(1.2, 1.8),
              rng.uniform(3.2, 4.5), float(rng.random() < 0.5), rng.uniform(0.5, 1.4), rng.uniform(0, 100))
    b.box(BUILDING, (cx, (y0 + y1) / 2, height / 2), (depth / 2, (y1 - y0) / 2, height / 2), params=params)


def _add_cross_building(b: _Builder, rng, y_face: float, facing: int, x0: float, x1: float, height: float,
                        depth: float = 12.0, walls: list | None = None) -> None:
    """A block whose facade is the plane ``y = y_face`` facing ``-y`` (facing=-1) or ``+y``."""
    if walls is not None:
        walls.append((x0, x1, y_face, height))
    cy = y_face - facing * depth / 2
    col = FACADE_COLOURS[rng.integers(len(FACADE_COLOURS))] * rng.uniform(0.85, 1.15, 3)
    bay = rng.uniform(2.2, 4.0)
    params = (*np.clip(col, 0.03, 0.9), float(rng.choice(3)), bay, bay * rng.uniform(0.35, 0.6),
              rng.uniform(2.8, 3.5), rng.uniform(1.2, 1.8), rng.uniform(3.2, 4.5), float(rng.random() < 0.5),
              rng.uniform(0.5, 1.4), rng.uniform(0, 100))
    b.box(BUILDING, ((x0 + x1) / 2, cy, height / 2), ((x1 - x0) / 2, depth / 2, height / 2), params=params)


def _blocked(y0: float, y1: float, road: Road, margin: float) -> bool:
    """Whether ``[y0, y1]`` overlaps the crossing road (plus ``margin``)."""
    if road.cross_y is None:
        return False
    lo = road.cross_y - road.cross_width / 2 - margin
    hi = road.cross_y + road.cross_width / 2 + margin
    return y1 > lo and y0 < hi


def _add_car(b: _Builder, rng, tracks: list[Track], position, yaw: float, velocity, moving: bool) -> Track:
    van = rng.random() < 0.12
    length = rng.uniform(4.6, 5.2) if van else rng.uniform(3.8, 4.8)
    width = rng.uniform(1.85, 2.0) if van else rng.uniform(1.65, 1.9)
    under_top = 0.33
    body_top = rng.uniform(0.95, 1.05) if van else rng.uniform(0.85, 1.0)
    roof = rng.uniform(1.9, 2.1) if van else rng.uniform(1.38, 1.6)
    colour = str(rng.choice(list(CAR_COLOURS)))
    paint = np.array(CAR_COLOURS[colour]) * rng.uniform(0.9, 1.1)
    model = "Van" if van else str(rng.choice(CAR_MODELS))
    track = Track(len(tracks), "Van" if van else "Car", model, colour, moving)
    x, y = position
    heading = np.array([-np.sin(yaw), np.cos(yaw)])  # car's local +x axis = heading (see yaw below)
    seed = rng.uniform(0, 100)
    cabin_len = length * (0.8 if van else rng.uniform(0.48, 0.58))
    cabin_shift = 0.0 if van else -rng.uniform(0.0, 0.12) * length
    vel = tuple(float(v) for v in velocity)
    # Boxes' local x is along the car; with yaw measured from +x, the car faces +y when yaw = pi/2.
    box_yaw = yaw + np.pi / 2
    common = (*paint, length, width, 0.32, seed)
    p = b.box(CAR_UNDER, (x, y, under_top / 2), (length * 0.46, width * 0.47, under_top / 2), box_yaw, vel,
              track.track_id, (*common, 0.0, 0.0, 0.0))
    track.primitives.append(p)
    p = b.box(CAR_BODY, (x, y, (under_top + body_top) / 2), (length / 2, width / 2, (body_top - under_top) / 2),
              box_yaw, vel, track.track_id, (*common, under_top, body_top, 0.0))
    track.primitives.append(p)
    cx, cy = x + heading[0] * cabin_shift, y + heading[1] * cabin_shift
    p = b.box(CAR_CABIN, (cx, cy, (body_top + roof) / 2), (cabin_len / 2, width * 0.45, (roof - body_top) / 2),
              box_yaw, vel, track.track_id, (*common, body_top, roof, cabin_shift))
    track.primitives.append(p)
    tracks.append(track)
    return track


DEFAULT_SPEED = (0.5, 1.5)  # metres per frame of the camera car


def _camera_path(rng: np.random.Generator, frames: int, x_cam: float, speed_range=DEFAULT_SPEED):
    key = (frames - 1) // 2
    times = np.arange(frames, dtype=np.float64) - key
    lo, hi = speed_range
    speed = lo + (hi - lo) * rng.random()  # the same draw as rng.uniform(lo, hi)
    accel = rng.uniform(-0.04, 0.04)
    yaw0 = np.radians(rng.uniform(-2.0, 2.0))
    yaw_rate = np.radians(rng.uniform(-0.6, 0.6))
    pitch0 = np.radians(rng.uniform(-1.5, 1.0))
    roll0 = np.radians(rng.uniform(-0.6, 0.6))
    poses = []
    for tau in times:
        yaw = yaw0 + yaw_rate * tau
        # Integrate the heading from the keyframe: y advances by the travelled distance.
        dist = speed * tau + 0.5 * accel * tau * abs(tau)
        mean_yaw = yaw0 + 0.5 * yaw_rate * tau
        pos = (x_cam - np.sin(mean_yaw) * dist, np.cos(mean_yaw) * dist,
               CAMERA_HEIGHT + rng.uniform(-0.01, 0.01))
        pitch = pitch0 + np.radians(rng.normal(0, 0.12))
        roll = roll0 + np.radians(rng.normal(0, 0.08))
        poses.append(camera_pose(pos, yaw, pitch, roll))
    return np.stack(poses), times, key, speed


def _free(intervals: list[tuple[float, float]], lo: float, hi: float) -> bool:
    return all(hi < a or lo > b for a, b in intervals)


def sample_scene(rng: np.random.Generator, frames: int = 5, speed: tuple[float, float] = DEFAULT_SPEED) -> Scene:
    """Draw a street scene and an N-frame camera path (keyframe at temporal index ``(N - 1) // 2``).

    ``speed``: the range of the camera car's speed in metres per frame, drawn uniformly.
    """
    road = _sample_road(rng)
    light = _sample_light(rng)
    lane_i = int(rng.integers(road.n_forward))
    x_cam = (lane_i + 0.5) * road.lane_width + rng.uniform(-0.3, 0.3)
    speed_range = speed
    poses, times, key, speed = _camera_path(rng, frames, x_cam, speed_range)
    t_lo, t_hi = float(times[0]), float(times[-1])
    # nothing behind this is ever in view (1.6 m per frame covers the default speeds)
    y_back = t_lo * max(1.6, speed_range[1] + 0.1) - 12.0
    y_end = rng.uniform(70.0, 115.0)  # the road ends at a row of buildings (T junction)

    b = _Builder()
    tracks: list[Track] = []
    sw_h = rng.uniform(0.11, 0.16)
    sw_col = np.array([0.46, 0.45, 0.43]) * rng.uniform(0.85, 1.2)
    tile = float(rng.choice([0.3, 0.4, 0.5, 0.6]))
    sw_params = (*sw_col, tile, 0, 0, 0, 0, 0, 0, 0, rng.uniform(0, 100))

    sides = ((+1, road.curb_right, road.sidewalk_width_right), (-1, road.curb_left, road.sidewalk_width_left))
    cross = road.cross_y
    rows: dict[int, list] = {+1: [], -1: []}
    end: list = []
    for side, curb, sw in sides:
        outer = curb + side * sw
        row = rows[side]
        # Sidewalks (raised slabs), interrupted by the crossing road.
        spans = [(y_back, y_end)]
        if cross is not None:
            c0, c1 = cross - road.cross_width / 2, cross + road.cross_width / 2
            spans = [(y_back, c0), (c1, y_end)]
            for y0, y1 in ((c0 - sw, c0), (c1, c1 + sw)):  # sidewalks along the crossing road
                xa, xb = sorted((curb, curb + side * 70.0))
                b.box(SIDEWALK, ((xa + xb) / 2, (y0 + y1) / 2, sw_h / 2), ((xb - xa) / 2, (y1 - y0) / 2, sw_h / 2),
                      params=sw_params)
        for y0, y1 in spans:
            xa, xb = sorted((curb, outer))
            b.box(SIDEWALK, ((xa + xb) / 2, (y0 + y1) / 2, sw_h / 2), ((xb - xa) / 2, (y1 - y0) / 2, sw_h / 2),
                  params=sw_params)
        # Buildings along the road, with alleys; a deeper block closes every alley.
        y = y_back
        while y < y_end:
            w = rng.uniform(6.0, 26.0)
            y0, y1 = y, min(y + w, y_end + 8.0)
            if _blocked(y0, y1, road, sw):
                corner = cross - road.cross_width / 2 - sw
                if corner - y0 > 4.0:  # the corner block ends at the crossing road's sidewalk
                    _add_building(b, rng, outer, side, y0, corner, rng.uniform(5.0, 22.0), walls=row)
                y = cross + road.cross_width / 2 + sw + 0.01
                continue
            if rng.random() < 0.15:  # an alley
                gap = rng.uniform(3.0, 8.0)
                _add_building(b, rng, outer + side * rng.uniform(12.0, 25.0), side, y0, y0 + gap + 4,
                              rng.uniform(6, 20))
                y = y0 + gap
                continue
            setback = rng.uniform(0.0, 1.5) if rng.random() < 0.5 else 0.0
            _add_building(b, rng, outer + side * setback, side, y0, y1, rng.uniform(5.0, 22.0), walls=row)
            y = y1
        # Street lights and signs on the sidewalk near the curb.
        y = y_back + rng.uniform(0, 15)
        pole_x = curb + side * 0.45
        while y < y_end - 5:
            if not _blocked(y - 1, y + 1, road, sw + 1):
                h = rng.uniform(4.5, 8.0)
                grey = rng.uniform(0.2, 0.45)
                b.box(POLE, (pole_x, y, h / 2), (0.09, 0.09, h / 2), params=(grey, grey, grey * 1.05))
                if rng.random() < 0.5:  # lamp arm over the road
                    b.box(POLE, (pole_x - side * 0.8, y, h - 0.1), (0.8, 0.06, 0.06), params=(grey, grey, grey))
                    b.box(POLE, (pole_x - side * 1.5, y, h - 0.22), (0.3, 0.15, 0.08),
                          params=(grey * 0.6, grey * 0.6, grey * 0.6))
                if rng.random() < 0.4:  # a sign plate facing the traffic
                    sign = [(0.6, 0.05, 0.04), (0.05, 0.15, 0.5), (0.75, 0.6, 0.05), (0.75, 0.75, 0.75)]
                    col = sign[rng.integers(len(sign))]
                    b.box(SIGN, (pole_x, y - 0.12, rng.uniform(2.2, 2.8)), (0.32, 0.02, 0.32),
                          params=(*col, 0, 0, 0, 0, 0, 0, 0, 0, rng.uniform(0, 100)))
            y += rng.uniform(12.0, 30.0)
        # Trees on some streets.
        if rng.random() < 0.55:
            y = y_back + rng.uniform(0, 10)
            tree_x = curb + side * min(1.2, sw * 0.45)
            while y < y_end - 5:
                if not _blocked(y - 3, y + 3, road, sw):
                    th = rng.uniform(2.0, 3.5)
                    r = rng.uniform(1.2, 2.4)
                    bark = np.array([0.22, 0.16, 0.11]) * rng.uniform(0.7, 1.2)
                    b.box(TRUNK, (tree_x, y, th / 2), (0.15, 0.15, th / 2), params=(*bark,))
                    leaf = np.array([0.10, 0.20, 0.06]) * rng.uniform(0.7, 1.4, 3)
                    b.sphere(FOLIAGE, (tree_x + rng.uniform(-0.3, 0.3) * side, y, th + 0.7 * r), r,
                             params=(*leaf, 0, 0, 0, 0, 0, 0, 0, 0, rng.uniform(0, 100)))
                y += rng.uniform(7.0, 16.0)

    # The row of buildings closing the road, and blocks far along the crossing road.
    x = -70.0
    while x < 70.0:
        w = rng.uniform(8.0, 25.0)
        _add_cross_building(b, rng, y_end + road.sidewalk_width_right, -1, x, x + w, rng.uniform(6, 24), walls=end)
        x += w
    if cross is not None:
        for side in (+1, -1):
            xf = side * rng.uniform(45.0, 70.0)
            _add_building(b, rng, xf, side, cross - 40, cross + 40, rng.uniform(8, 25))

    # Parked cars (static) in the parking strips.
    for edge, curb in ((road.edge_right, road.curb_right), (road.edge_left, road.curb_left)):
        if abs(curb - edge) < 2.0:
            continue
        y = y_back + rng.uniform(0, 6)
        while y < min(y_end - 5, 60.0):
            length = 4.6
            if rng.random() < 0.7 and not _blocked(y - 3, y + 3, road, 3.0):
                yaw = (0.0 if rng.random() < 0.8 else np.pi) + np.radians(rng.uniform(-3, 3))
                _add_car(b, rng, tracks, ((edge + curb) / 2 + rng.uniform(-0.15, 0.15), y + length / 2), yaw,
                         (0.0, 0.0, 0.0), False)
            y += length + rng.uniform(0.8, 5.0)

    # Moving cars: colinear with the camera, oncoming and crossing.
    lanes: dict[float, list[tuple[float, float]]] = {}

    def occupy(lane_x, y, v, length, y_min_gap=1.0) -> bool:
        y_a = (y + t_lo * v - length / 2 - y_min_gap, y + t_lo * v + length / 2 + y_min_gap)
        y_b = (y + t_hi * v - length / 2 - y_min_gap, y + t_hi * v + length / 2 + y_min_gap)
        lo, hi = min(y_a[0], y_b[0]), max(y_a[1], y_b[1])
        taken = lanes.setdefault(round(lane_x, 2), [])
        if not _free(taken, lo, hi):
            return False
        taken.append((lo, hi))
        return True

    cam_lane = round((lane_i + 0.5) * road.lane_width, 2)
    # The camera's own lane: keep clear of the camera over the clip.
    lanes[cam_lane] = [(t_lo * speed - 3.0, t_hi * speed + 3.0)]
    n_colinear = int(rng.choice(4, p=[0.15, 0.4, 0.3, 0.15]))
    for _ in range(n_colinear * 3):
        if n_colinear == 0:
            break
        li = int(rng.integers(road.n_forward))
        lane_x = (li + 0.5) * road.lane_width
        v = speed * rng.uniform(0.6, 1.35)
        y = rng.uniform(6.0, 45.0) if round(lane_x, 2) == cam_lane else rng.uniform(-4.0, 45.0)
        if _blocked(y - 3, y + 3, road, 0.0) or not occupy(lane_x, y, v, 5.0):
            continue
        _add_car(b, rng, tracks, (lane_x + rng.uniform(-0.2, 0.2), y), np.radians(rng.uniform(-1, 1)),
                 (0.0, v, 0.0), True)
        n_colinear -= 1
    n_oncoming = int(rng.choice(4, p=[0.2, 0.4, 0.25, 0.15]))
    for _ in range(n_oncoming * 3):
        if n_oncoming == 0:
            break
        li = int(rng.integers(road.n_backward))
        lane_x = -(li + 0.5) * road.lane_width
        v = -rng.uniform(0.5, 1.5)
        y = rng.uniform(6.0, 70.0)
        if _blocked(y - 3, y + 3, road, 0.0) or not occupy(lane_x, y, v, 5.0):
            continue
        _add_car(b, rng, tracks, (lane_x + rng.uniform(-0.2, 0.2), y), np.pi + np.radians(rng.uniform(-1, 1)),
                 (0.0, v, 0.0), True)
        n_oncoming -= 1
    if cross is not None:
        for k in range(int(rng.choice(3, p=[0.25, 0.5, 0.25]))):
            direction = 1.0 if k % 2 == 0 else -1.0
            lane_y = cross - direction * road.cross_width / 4
            v = direction * rng.uniform(0.3, 1.0)
            x0 = rng.uniform(-12.0, 12.0)
            yaw = (-np.pi / 2 if direction > 0 else np.pi / 2) + np.radians(rng.uniform(-1, 1))
            _add_car(b, rng, tracks, (x0, lane_y), yaw, (v, 0.0, 0.0), True)

    kind, material, center, half, yaw, velocity, track, params = b.arrays()

    def table(items):
        arr = np.array(items, np.float64).reshape(-1, 4)
        return arr[np.argsort(arr[:, 0], kind="stable")]

    walls = {"right": table(rows[+1]), "left": table(rows[-1]), "end": table(end)}
    return Scene(kind=kind, material=material, center=center, half=half, yaw=yaw, velocity=velocity,
                 track=track, params=params, tracks=tracks, road=road, light=light, poses=poses, times=times,
                 key=key, walls=walls)
