"""Triangle-mesh primitives (numpy) for the obstacles, and a builder that merges them.

Each primitive is built standing on the origin (base at z = 0) with x forward; callers
place it with ``MeshBuilder.add(..., yaw, position)``.
"""

from __future__ import annotations

import numpy as np


def _ring(radius: float, z: float, n: int) -> np.ndarray:
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.stack([radius * np.cos(a), radius * np.sin(a), np.full(n, z)], axis=1)


def _band(lo: int, hi: int, n: int) -> np.ndarray:
    """Quads between two rings of ``n`` vertices starting at indices lo and hi."""
    i = np.arange(n)
    j = (i + 1) % n
    return np.concatenate(
        [np.stack([lo + i, lo + j, hi + j], 1), np.stack([lo + i, hi + j, hi + i], 1)]
    )


def _fan(centre: int, start: int, n: int, flip: bool) -> np.ndarray:
    i = np.arange(n)
    j = (i + 1) % n
    tri = np.stack([np.full(n, centre), start + j, start + i], 1)
    return tri[:, [0, 2, 1]] if flip else tri


def cylinder(r_bottom: float, r_top: float, height: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Closed frustum (a cone when r_top is 0)."""
    v = np.concatenate(
        [_ring(r_bottom, 0.0, n), _ring(r_top, height, n), [[0, 0, 0], [0, 0, height]]]
    )
    tris = np.concatenate(
        [_band(0, n, n), _fan(2 * n, 0, n, flip=False), _fan(2 * n + 1, n, n, flip=True)]
    )
    return v, tris


def ellipsoid(radii: tuple[float, float, float], n: int) -> tuple[np.ndarray, np.ndarray]:
    """UV ellipsoid resting on z = 0, ``n`` segments around and n // 2 + 1 rings."""
    rings = max(n // 2, 2)
    phi = np.linspace(0, np.pi, rings + 1)[1:-1]
    verts = [np.array([[0.0, 0.0, -1.0]])]
    for p in phi:
        ring = _ring(np.sin(p), 0.0, n)
        ring[:, 2] = -np.cos(p)
        verts.append(ring)
    verts.append(np.array([[0.0, 0.0, 1.0]]))
    v = np.concatenate(verts) * np.asarray(radii)
    v[:, 2] += radii[2]
    top = len(v) - 1
    tris = [_fan(0, 1, n, flip=True)]
    for k in range(len(phi) - 1):
        tris.append(_band(1 + k * n, 1 + (k + 1) * n, n))
    tris.append(_fan(top, 1 + (len(phi) - 1) * n, n, flip=False))
    return v, np.concatenate(tris)


def box(length: float, width: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box centred on the origin in x and y, base at z = 0."""
    x, y = length / 2, width / 2
    corners = np.array([[-x, -y], [x, -y], [x, y], [-x, y]])
    v = np.concatenate([np.c_[corners, np.zeros(4)], np.c_[corners, np.full(4, height)]])
    caps = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7]])
    return v, np.concatenate([caps, _band(0, 4, 4)])


def jitter(v: np.ndarray, amount: float, rng: np.random.Generator) -> np.ndarray:
    """Irregular shape (rocks, bushes): scale each vertex radially by 1 +- amount."""
    centre = v.mean(axis=0)
    return centre + (v - centre) * (1.0 + amount * rng.uniform(-1, 1, (len(v), 1)))


ROCK_SHAPE = (1.0, 0.8, 0.6)
"""A rock's radii as shares of its size (long, wide, high)."""


def rock_mesh(
    size: float, segments: int, amount: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """An irregular rock of radius ``size`` resting on z = 0 (beside or on the trail)."""
    v, t = ellipsoid(tuple(size * np.array(ROCK_SHAPE)), segments)
    return jitter(v, amount, rng), t


class MeshBuilder:
    """Accumulates placed primitives into one vertex / triangle / material array."""

    def __init__(self) -> None:
        self._verts: list[np.ndarray] = []
        self._tris: list[np.ndarray] = []
        self._mats: list[np.ndarray] = []
        self._count = 0

    def add(
        self, mesh: tuple[np.ndarray, np.ndarray], material: int, yaw: float, position: np.ndarray
    ) -> None:
        v, t = mesh
        c, s = np.cos(yaw), np.sin(yaw)
        rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        self._verts.append(v @ rot.T + position)
        self._tris.append(t + self._count)
        self._mats.append(np.full(len(t), material, dtype=np.uint8))
        self._count += len(v)

    @property
    def triangles(self) -> int:
        """Triangles added so far (callers number what they add by it)."""
        return sum(len(t) for t in self._tris)

    def build(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not self._verts:
            return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.uint8)
        return (
            np.concatenate(self._verts),
            np.concatenate(self._tris),
            np.concatenate(self._mats),
        )
