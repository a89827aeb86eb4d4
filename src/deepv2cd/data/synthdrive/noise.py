"""Band-limited procedural patterns evaluated on surface coordinates (metres).

Every pattern takes the pixel's *footprint* (how many metres of surface one pixel covers) and drops
the detail finer than it, the procedural form of mip-mapping. That keeps the textures free of
aliasing at low resolution (64 x 192), so that the same surface point looks the same from every frame
of a clip, which is the matching cue a multi-view network learns from.

All functions work on float32 numpy arrays of any (equal) shape.

Example:
    >>> import numpy as np
    >>> x = np.linspace(0, 10, 5, dtype=np.float32)
    >>> v = fbm2(x, x * 0, footprint=np.full(5, 0.01, np.float32), wavelength=4.0)
    >>> bool(np.all(np.abs(v) <= 1.0))
    True
"""

from __future__ import annotations

import numpy as np

# Lattice values for value noise. Fixed tables (not per clip): a clip's variety comes from the
# offsets and scales it passes in, so a clip is a function of its seed alone.
_N2 = 256
_TABLE2 = np.random.default_rng(0x5D2).random(_N2 * _N2, dtype=np.float32)
_GRID2 = _TABLE2.reshape(_N2, _N2)
# For each cell (row j, column i): the values at (i, j), (i+1, j), (i, j+1), (i+1, j+1).
_CORNERS2 = np.stack([_GRID2, np.roll(_GRID2, -1, 1), np.roll(_GRID2, -1, 0), np.roll(np.roll(_GRID2, -1, 0), -1, 1)],
                     axis=-1).reshape(_N2 * _N2, 4).copy()
_N3 = 64
_TABLE3 = np.random.default_rng(0x5D3).random(_N3 * _N3 * _N3, dtype=np.float32)

# Successive octaves are rotated so that the lattice axes never line up.
_ROT_C, _ROT_S = np.float32(np.cos(0.61)), np.float32(np.sin(0.61))


def _smooth(t: np.ndarray) -> np.ndarray:
    return t * t * (3.0 - 2.0 * t)


def value_noise2(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Smooth 2D value noise in [0, 1] with unit lattice spacing (period 256)."""
    xf = np.floor(x)
    yf = np.floor(y)
    sx = _smooth(x - xf)
    sy = _smooth(y - yf)
    idx = ((yf.astype(np.int32) & (_N2 - 1)) << 8) | (xf.astype(np.int32) & (_N2 - 1))
    corners = _CORNERS2[idx]  # one gather of the cell's four lattice values
    a, b, c, d = corners[..., 0], corners[..., 1], corners[..., 2], corners[..., 3]
    ab = a + (b - a) * sx
    cd = c + (d - c) * sx
    return ab + (cd - ab) * sy


def value_noise3(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Smooth 3D value noise in [0, 1] with unit lattice spacing (period 64)."""
    m = _N3 - 1
    xf, yf, zf = np.floor(x), np.floor(y), np.floor(z)
    sx, sy, sz = _smooth(x - xf), _smooth(y - yf), _smooth(z - zf)
    ix = xf.astype(np.int32) & m
    iy = yf.astype(np.int32) & m
    iz = zf.astype(np.int32) & m
    ix1, iy1, iz1 = (ix + 1) & m, ((iy + 1) & m) << 6, ((iz + 1) & m) << 12
    iy, iz = iy << 6, iz << 12
    t = _TABLE3
    c000, c100 = t[ix | iy | iz], t[ix1 | iy | iz]
    c010, c110 = t[ix | iy1 | iz], t[ix1 | iy1 | iz]
    c001, c101 = t[ix | iy | iz1], t[ix1 | iy | iz1]
    c011, c111 = t[ix | iy1 | iz1], t[ix1 | iy1 | iz1]
    x00 = c000 + (c100 - c000) * sx
    x10 = c010 + (c110 - c010) * sx
    x01 = c001 + (c101 - c001) * sx
    x11 = c011 + (c111 - c011) * sx
    y0 = x00 + (x10 - x00) * sy
    y1 = x01 + (x11 - x01) * sy
    return y0 + (y1 - y0) * sz


def octave_weight(wavelength: float, footprint: np.ndarray) -> np.ndarray:
    """How much of an octave survives a pixel footprint: 1 when it spans >= 2 pixels, 0 below 1."""
    return np.clip(np.float32(wavelength) / np.maximum(footprint, 1e-6) - 1.0, 0.0, 1.0)


def fbm2(x: np.ndarray, y: np.ndarray, footprint: np.ndarray, wavelength: float, octaves: int = 4,
         gain: float = 0.5, offset: float = 0.0) -> np.ndarray:
    """Filtered fractal value noise on a surface, zero mean, about [-0.5, 0.5].

    Args:
        x, y: surface coordinates in metres.
        footprint: metres of surface per pixel; octaves finer than it fade to their mean.
        wavelength: lattice spacing of the coarsest octave in metres.
        octaves: number of octaves, each half the wavelength of the previous one.
        gain: amplitude ratio between octaves.
        offset: decorrelates two uses of the same coordinates.
    """
    out = np.zeros_like(x)
    amp, lam, norm = 1.0, float(wavelength), 0.0
    u, v = x, y
    for k in range(octaves):
        w = octave_weight(lam, footprint)
        norm += amp
        live = np.flatnonzero(w > 0)
        if len(live) > 0.6 * w.size:
            n = value_noise2(u / lam + offset + 17.3 * k, v / lam - offset + 5.9 * k) - 0.5
            out += (amp * n) * w
        elif len(live):  # only the nearer pixels resolve this octave: evaluate it there alone
            off = offset if np.ndim(offset) == 0 else offset[live]
            n = value_noise2(u[live] / lam + off + 17.3 * k, v[live] / lam - off + 5.9 * k) - 0.5
            out[live] += (amp * n) * w[live]
        amp *= gain
        lam *= 0.5
        u, v = _ROT_C * u - _ROT_S * v, _ROT_S * u + _ROT_C * v
    return out / np.float32(norm * 0.5)


def fbm3(x: np.ndarray, y: np.ndarray, z: np.ndarray, footprint: np.ndarray, wavelength: float,
         octaves: int = 3, gain: float = 0.5, offset: float = 0.0) -> np.ndarray:
    """Filtered 3D fractal value noise (solid texture), zero mean, about [-0.5, 0.5]."""
    out = np.zeros_like(x)
    amp, lam, norm = 1.0, float(wavelength), 0.0
    for k in range(octaves):
        w = octave_weight(lam, footprint)
        norm += amp
        live = np.flatnonzero(w > 0)
        if len(live) > 0.6 * w.size:
            n = value_noise3(x / lam + offset + 7.1 * k, y / lam + 3.3 * k, z / lam - offset) - 0.5
            out += (amp * n) * w
        elif len(live):
            off = offset if np.ndim(offset) == 0 else offset[live]
            n = value_noise3(x[live] / lam + off + 7.1 * k, y[live] / lam + 3.3 * k, z[live] / lam - off) - 0.5
            out[live] += (amp * n) * w[live]
        amp *= gain
        lam *= 0.5
    return out / np.float32(norm * 0.5)


def _pulse_integral(x: np.ndarray, period: float, width: float) -> np.ndarray:
    cell = np.floor(x / period)
    return cell * width + np.clip(x - cell * period, 0.0, width)


def pulse(x: np.ndarray, period: float, width: float, footprint: np.ndarray) -> np.ndarray:
    """Box-filtered pulse train: share of the pixel lying in ``[k period, k period + width)``.

    Exact for any footprint: far away (footprint >> period) it tends to the duty cycle
    ``width / period`` instead of aliasing.
    """
    half = np.maximum(footprint, 1e-4) * 0.5
    hi = _pulse_integral(x + half, period, width)
    lo = _pulse_integral(x - half, period, width)
    return (hi - lo) / (2.0 * half)


def band(x: np.ndarray, lo, hi, footprint: np.ndarray) -> np.ndarray:
    """Box-filtered indicator of the interval ``[lo, hi]`` (scalars or arrays)."""
    half = np.maximum(footprint, 1e-4) * 0.5
    return np.clip((np.minimum(x + half, hi) - np.maximum(x - half, lo)) / (2.0 * half), 0.0, 1.0)


def cell_random(i: np.ndarray, j: np.ndarray, salt: int = 0) -> np.ndarray:
    """A random value in [0, 1) per integer cell ``(i, j)`` (bricks, tiles, windows)."""
    ii = (i.astype(np.int64) * 73856093 + salt * 83492791) & (_N2 - 1)
    jj = (j.astype(np.int64) * 19349663 + salt * 2654435761) & (_N2 - 1)
    return _TABLE2[(jj << 8) | ii]
