"""Seeded value noise: the one source of randomness that is a function of position.

The world is infinite and built lazily, so its features (hills, grass patches, textures)
must not depend on the order tiles are built in. Hashing lattice coordinates with the
seed gives the same value wherever and whenever a point is evaluated.
"""

from __future__ import annotations

import numpy as np

_M1 = np.uint64(0x9E3779B97F4A7C15)
_M2 = np.uint64(0xBF58476D1CE4E5B9)
_M3 = np.uint64(0x94D049BB133111EB)
_MASK53 = np.uint64((1 << 53) - 1)


def _hash(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """Uniform [0, 1) from integer lattice coordinates (splitmix64 finaliser)."""
    with np.errstate(over="ignore"):
        h = ix.astype(np.uint64) * _M1 ^ (iy.astype(np.uint64) * _M2) ^ np.uint64(seed) * _M3
        h ^= h >> np.uint64(30)
        h *= _M2
        h ^= h >> np.uint64(27)
        h *= _M3
        h ^= h >> np.uint64(31)
    return (h & _MASK53).astype(np.float64) / float(1 << 53)


def value_noise(x: np.ndarray, y: np.ndarray, wavelength: float, seed: int) -> np.ndarray:
    """Smooth noise in [0, 1) with features of about ``wavelength`` metres."""
    gx = np.asarray(x, dtype=np.float64) / wavelength
    gy = np.asarray(y, dtype=np.float64) / wavelength
    fx = np.floor(gx)
    fy = np.floor(gy)
    ix = fx.astype(np.int64)
    iy = fy.astype(np.int64)
    tx = gx - fx
    ty = gy - fy
    tx = tx * tx * (3.0 - 2.0 * tx)
    ty = ty * ty * (3.0 - 2.0 * ty)
    a = _hash(ix, iy, seed)
    b = _hash(ix + 1, iy, seed)
    c = _hash(ix, iy + 1, seed)
    d = _hash(ix + 1, iy + 1, seed)
    return (a + (b - a) * tx) + ((c + (d - c) * tx) - (a + (b - a) * tx)) * ty


def fbm(x: np.ndarray, y: np.ndarray, wavelength: float, octaves: int, seed: int) -> np.ndarray:
    """Fractal sum of value noise (halving wavelength and amplitude), in [0, 1)."""
    total = np.zeros(np.broadcast(x, y).shape)
    amplitude, norm = 1.0, 0.0
    for octave in range(octaves):
        total += amplitude * value_noise(x, y, wavelength / 2**octave, seed + 7919 * octave)
        norm += amplitude
        amplitude *= 0.5
    return total / norm


def noise_1d(s: np.ndarray, wavelength: float, seed: int) -> np.ndarray:
    """Smooth noise in [-1, 1) along a line (the trail's heading)."""
    return 2.0 * value_noise(s, np.zeros_like(s), wavelength, seed) - 1.0


def smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    """0 below edge0, 1 above edge1, a smooth ramp between."""
    t = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)
