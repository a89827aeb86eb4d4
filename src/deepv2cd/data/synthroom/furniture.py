"""Furniture, fittings and clutter of SynthRoom, each built in its own frame.

An item's origin is on the floor at the centre of its footprint, its front faces local ``-y``
(its back goes against a wall); :mod:`.sampling` places and turns it. Every draw comes from the
``Generator`` passed in, in a fixed order, so a room is a function of its seed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .scene import BOOK, FABRIC, METAL, PAINTED, PLANT, PLASTIC, RUG, SCREEN, WOOD

# Linear albedos.
_PAINTS = np.array([(0.80, 0.78, 0.72), (0.72, 0.74, 0.76), (0.70, 0.64, 0.52), (0.55, 0.62, 0.66),
                    (0.68, 0.56, 0.50), (0.50, 0.58, 0.46), (0.82, 0.80, 0.80), (0.40, 0.45, 0.55),
                    (0.74, 0.70, 0.60), (0.60, 0.48, 0.40)], np.float32)
_WOODS = np.array([(0.45, 0.28, 0.15), (0.60, 0.42, 0.25), (0.30, 0.18, 0.10), (0.70, 0.55, 0.38),
                   (0.20, 0.12, 0.07), (0.55, 0.45, 0.35)], np.float32)
_FABRICS = np.array([(0.35, 0.10, 0.08), (0.10, 0.18, 0.35), (0.45, 0.45, 0.42), (0.15, 0.30, 0.18),
                     (0.60, 0.52, 0.40), (0.08, 0.08, 0.09), (0.55, 0.25, 0.10), (0.30, 0.30, 0.45)], np.float32)


def _colour(rng, palette: np.ndarray, jitter: float = 0.08) -> np.ndarray:
    c = palette[rng.integers(len(palette))] * rng.uniform(1 - jitter, 1 + jitter, 3)
    return np.clip(c, 0.01, 0.95).astype(np.float32)


def _random_colour(rng) -> np.ndarray:
    return (rng.uniform(0.03, 0.85, 3) * rng.uniform(0.4, 1.0)).astype(np.float32)


def _params(colour, variant: float = 0.0, scale: float = 1.0, seed: float = 0.0, colour2=(0.0, 0.0, 0.0),
            extra=(0.0, 0.0, 0.0)) -> tuple:
    return (*colour, variant, scale, seed, *colour2, *extra)


@dataclass
class _Part:
    material: int
    center: tuple[float, float, float]
    half: tuple[float, float, float]
    params: tuple
    sphere: bool = False


@dataclass
class _Item:
    parts: list[_Part]
    half: tuple[float, float]  # footprint half sizes (x, y)
    tops: list[tuple[float, float, float, float]] = field(default_factory=list)  # (z, hx, hy, y0) surfaces


def _legs(material, params, hx, hy, height, r=0.025) -> list[_Part]:
    return [_Part(material, (sx * (hx - r - 0.02), sy * (hy - r - 0.02), height / 2), (r, r, height / 2), params)
            for sx in (-1, 1) for sy in (-1, 1)]


def _table(rng) -> _Item:
    w, d, h = rng.uniform(0.8, 1.8), rng.uniform(0.6, 1.0), rng.uniform(0.70, 0.78)
    p = _params(_colour(rng, _WOODS), 0, rng.uniform(0.8, 1.5), rng.uniform(0, 100))
    parts = [_Part(WOOD, (0, 0, h - 0.02), (w / 2, d / 2, 0.02), p)] + _legs(WOOD, p, w / 2, d / 2, h - 0.04)
    return _Item(parts, (w / 2, d / 2), [(h, w / 2 - 0.05, d / 2 - 0.05, 0.0)])


def _chair(rng) -> _Item:
    s = rng.uniform(0.42, 0.5)
    p = _params(_colour(rng, _WOODS if rng.random() < 0.6 else _FABRICS), 0, 1.0, rng.uniform(0, 100))
    parts = [_Part(WOOD, (0, 0, 0.44), (s / 2, s / 2, 0.025), p),
             _Part(WOOD, (0, s / 2 - 0.02, 0.69), (s / 2, 0.02, 0.22), p)] + _legs(WOOD, p, s / 2, s / 2, 0.42, 0.018)
    return _Item(parts, (s / 2, s / 2))


def _sofa(rng) -> _Item:
    w, d = rng.uniform(1.5, 2.4), rng.uniform(0.8, 1.0)
    c = _colour(rng, _FABRICS)
    p = _params(c, 0, rng.uniform(0.5, 1.0), rng.uniform(0, 100))
    parts = [_Part(FABRIC, (0, 0, 0.22), (w / 2, d / 2, 0.22), p),
             _Part(FABRIC, (0, d / 2 - 0.1, 0.58), (w / 2, 0.1, 0.36), p),
             _Part(FABRIC, (-(w / 2 - 0.1), 0, 0.32), (0.1, d / 2, 0.32), p),
             _Part(FABRIC, (w / 2 - 0.1, 0, 0.32), (0.1, d / 2, 0.32), p)]
    n = int(rng.integers(1, 4))
    for k in range(n):  # cushions in another colour
        cw = (w - 0.3) / n
        parts.append(_Part(FABRIC, (-(w / 2 - 0.15) + cw * (k + 0.5), d / 2 - 0.28, 0.62), (cw / 2 - 0.03, 0.07, 0.18),
                           _params(_colour(rng, _FABRICS), 1, 0.3, rng.uniform(0, 100))))
    return _Item(parts, (w / 2, d / 2))


def _bed(rng) -> _Item:
    w, length = rng.uniform(1.0, 1.8), rng.uniform(1.9, 2.1)
    wood = _params(_colour(rng, _WOODS), 0, 1.0, rng.uniform(0, 100))
    sheet = _params(_colour(rng, _FABRICS), 2, rng.uniform(0.2, 0.5), rng.uniform(0, 100), _random_colour(rng))
    parts = [_Part(WOOD, (0, 0, 0.15), (w / 2, length / 2, 0.15), wood),
             _Part(FABRIC, (0, -0.05, 0.38), (w / 2 - 0.02, length / 2 - 0.06, 0.09), sheet),
             _Part(WOOD, (0, length / 2 - 0.03, 0.55), (w / 2, 0.03, 0.55), wood),
             _Part(FABRIC, (0, length / 2 - 0.3, 0.52), (w / 2 - 0.12, 0.18, 0.06),
                   _params((0.8, 0.8, 0.78), 0, 0.3, rng.uniform(0, 100)))]
    return _Item(parts, (w / 2, length / 2))


def _book_rows(rng, x0, x1, z, depth, y, max_height) -> list[_Part]:
    """Rows of books on a shelf from ``x0`` to ``x1``: each row one box with a striped spine texture."""
    parts, x = [], x0 + rng.uniform(0, 0.1)
    while x < x1 - 0.1:
        w = min(rng.uniform(0.12, 0.5), x1 - x)
        h = rng.uniform(0.6, 0.95) * max_height
        if rng.random() < 0.85:
            parts.append(_Part(BOOK, (x + w / 2, y, z + h / 2), (w / 2, depth / 2, h / 2),
                               _params(_random_colour(rng), 0, rng.uniform(0.02, 0.05), rng.uniform(0, 100))))
        x += w + rng.uniform(0.0, 0.15)
    return parts


def _bookcase(rng) -> _Item:
    w, d, h = rng.uniform(0.6, 1.3), rng.uniform(0.28, 0.4), rng.uniform(1.0, 2.1)
    p = _params(_colour(rng, _WOODS if rng.random() < 0.6 else _PAINTS), 0, 1.0, rng.uniform(0, 100))
    t = 0.02
    parts = [_Part(WOOD, (-(w / 2 - t), 0, h / 2), (t, d / 2, h / 2), p),
             _Part(WOOD, (w / 2 - t, 0, h / 2), (t, d / 2, h / 2), p),
             _Part(WOOD, (0, d / 2 - 0.01, h / 2), (w / 2, 0.01, h / 2), p)]
    shelves = int(rng.integers(3, 7))
    gap = h / shelves
    for k in range(shelves + 1):
        z = min(k * gap, h - t)
        parts.append(_Part(WOOD, (0, 0, z + t / 2 if k < shelves else h - t / 2), (w / 2, d / 2, t / 2), p))
        if k < shelves:
            parts += _book_rows(rng, -w / 2 + 2 * t, w / 2 - 2 * t, z + t, d * 0.8, -0.01, gap - 2.5 * t)
    return _Item(parts, (w / 2, d / 2), [(h, w / 2 - 0.03, d / 2 - 0.03, 0.0)])


def _cabinet(rng) -> _Item:
    w, d, h = rng.uniform(0.5, 1.6), rng.uniform(0.4, 0.6), rng.uniform(0.5, 1.1)
    p = _params(_colour(rng, _WOODS if rng.random() < 0.5 else _PAINTS), 1, rng.uniform(0.15, 0.3), rng.uniform(0, 100))
    return _Item([_Part(PAINTED, (0, 0, h / 2), (w / 2, d / 2, h / 2), p)], (w / 2, d / 2),
                 [(h, w / 2 - 0.03, d / 2 - 0.03, 0.0)])


def _desk(rng) -> _Item:
    item = _table(rng)
    h = item.tops[0][0]
    w, d = item.half
    sw, sh = rng.uniform(0.25, 0.35), rng.uniform(0.17, 0.25)
    # a monitor on a stand at the back of the desk
    item.parts += [_Part(SCREEN, (rng.uniform(-0.3, 0.3) * w, d - 0.15, h + 0.12 + sh), (sw, 0.02, sh),
                         _params((0.02, 0.02, 0.025))),
                   _Part(METAL, (0, d - 0.12, h + 0.06), (0.03, 0.03, 0.06), _params((0.3, 0.3, 0.3)))]
    item.tops = [(h, w - 0.05, d * 0.5, -d * 0.4)]
    return item


def _tv_stand(rng) -> _Item:
    item = _cabinet(rng)
    h = item.tops[0][0]
    tw = min(item.half[0] * 0.95, rng.uniform(0.4, 0.7))
    th = tw * rng.uniform(0.55, 0.6)
    item.parts.append(_Part(SCREEN, (0, 0.05, h + th + 0.05), (tw, 0.03, th), _params((0.015, 0.015, 0.02))))
    item.tops = []
    return item


def _floor_lamp(rng) -> _Item:
    h = rng.uniform(1.3, 1.7)
    shade = _params(_colour(rng, _PAINTS), 0, 0.3, rng.uniform(0, 100))
    return _Item([_Part(METAL, (0, 0, 0.02), (0.15, 0.15, 0.02), _params((0.25, 0.25, 0.27))),
                  _Part(METAL, (0, 0, h / 2), (0.015, 0.015, h / 2), _params((0.25, 0.25, 0.27))),
                  _Part(FABRIC, (0, 0, h), (0.18, 0.18, 0.14), shade)], (0.18, 0.18))


def _plant(rng) -> _Item:
    r = rng.uniform(0.2, 0.4)
    pot = rng.uniform(0.12, 0.2)
    ph = rng.uniform(0.25, 0.45)
    return _Item([_Part(PLASTIC, (0, 0, ph / 2), (pot, pot, ph / 2), _params(_random_colour(rng), 0, 0.5)),
                  _Part(PLANT, (0, 0, ph + r * 0.8), (r, r, r), _params((0.08, 0.22, 0.06), 0, 0.25,
                                                                         rng.uniform(0, 100)), sphere=True)],
                 (max(r, pot), max(r, pot)))


def _boxes(rng) -> _Item:
    parts, z = [], 0.0
    w, d = rng.uniform(0.3, 0.6), rng.uniform(0.3, 0.5)
    for _ in range(int(rng.integers(1, 4))):
        h = rng.uniform(0.2, 0.45)
        centre = (rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), z + h / 2)
        cardboard = _params(np.array([0.45, 0.32, 0.18]) * rng.uniform(0.8, 1.2, 3), 2, 0.2, rng.uniform(0, 100))
        parts.append(_Part(PAINTED, centre, (w / 2, d / 2, h / 2), cardboard))
        z += h
        w, d = w * rng.uniform(0.7, 1.0), d * rng.uniform(0.7, 1.0)
    return _Item(parts, (0.35, 0.3), [(z, w / 2 - 0.02, d / 2 - 0.02, 0.0)])


def _rug(rng) -> _Item:
    w, d = rng.uniform(1.0, 2.5), rng.uniform(0.7, 1.8)
    p = _params(_random_colour(rng), float(rng.integers(0, 3)), rng.uniform(0.1, 0.4), rng.uniform(0, 100),
                _random_colour(rng))
    return _Item([_Part(RUG, (0, 0, 0.005), (w / 2, d / 2, 0.005), p)], (w / 2, d / 2))


_AGAINST_WALL = (_sofa, _bed, _bookcase, _cabinet, _desk, _tv_stand, _bookcase, _cabinet, _plant, _floor_lamp)
_FREE = (_table, _chair, _chair, _boxes, _plant, _cabinet, _sofa, _floor_lamp)


def _clutter(rng, z, hx, hy) -> list[_Part]:
    """Small objects on a top surface of half size ``(hx, hy)`` at height ``z`` (item frame)."""
    parts = []
    for _ in range(int(rng.integers(0, 5))):
        x, y = rng.uniform(-hx, hx), rng.uniform(-hy, hy)
        if rng.random() < 0.3:
            r = rng.uniform(0.03, 0.1)
            parts.append(_Part(PLASTIC, (x, y, z + r), (r, r, r), _params(_random_colour(rng), 1, 0.05), sphere=True))
        else:
            s = rng.uniform(0.03, min(0.2, hx, hy) + 0.03, 3)
            s[2] = rng.uniform(0.02, 0.2)
            mat = BOOK if rng.random() < 0.3 else PLASTIC
            parts.append(_Part(mat, (x, y, z + s[2]), tuple(s),
                               _params(_random_colour(rng), 2, 0.03, rng.uniform(0, 100))))
    return parts
