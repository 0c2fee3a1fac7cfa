"""The winding trail: a centreline sampled finely, with nearest-point queries.

The heading stays within ``max_heading_deg`` of the +x axis, so the trail never turns back
on itself and ``x`` grows monotonically; bends come from smooth 1-D noise. Monotone ``x``
also makes nearest-point queries cheap: only samples within the query's distance bound in
``x`` can be nearest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from online_trav.config import SynthTrailConfig
from online_trav.sources.synthetic.noise import noise_1d

_TRUNCATE = 4.0
"""The grade's smoothing kernel reaches this many standard deviations."""
_CHUNK = 4096
"""Query rows handled at once (bounds the candidate matrix)."""


def _smooth(values: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing with the end values held beyond both ends."""
    radius = max(int(_TRUNCATE * sigma + 0.5), 1)
    k = np.arange(-radius, radius + 1)
    kernel = np.exp(-0.5 * (k / sigma) ** 2)
    return np.convolve(np.pad(values, radius, mode="edge"), kernel / kernel.sum(), mode="valid")


@dataclass
class TrailQuery:
    """Where points lie relative to the trail: arc length, signed lateral offset (left +)."""

    s: np.ndarray
    lateral: np.ndarray
    curvature: np.ndarray


class Trail:
    """Centreline from ``-behind_m`` to ``length_m + ahead_m`` of arc length."""

    def __init__(self, cfg: SynthTrailConfig, length_m: float, seed: int) -> None:
        self.cfg = cfg
        step = cfg.sample_step_m
        self.s = np.arange(-cfg.behind_m, length_m + cfg.ahead_m + step, step)
        max_heading = np.radians(cfg.max_heading_deg)
        # heading is 0 at s = 0 so that the route starts along +x
        wobble = noise_1d(self.s, cfg.bend_wavelength_m, seed)
        wobble -= noise_1d(np.zeros(1), cfg.bend_wavelength_m, seed)[0]
        self.heading = np.clip(wobble, -1.0, 1.0) * max_heading
        dxy = np.stack([np.cos(self.heading), np.sin(self.heading)], axis=1) * step
        xy = np.cumsum(dxy, axis=0)
        self.xy = xy - xy[np.searchsorted(self.s, 0.0)]
        self.tangent = dxy / step
        self.normal = np.stack([-self.tangent[:, 1], self.tangent[:, 0]], axis=1)
        self.curvature = np.gradient(self.heading, step)
        self.grade: np.ndarray | None = None

    def set_grade(self, terrain_height: np.ndarray) -> None:
        """Trail surface height per sample: the terrain under it, smoothed along the trail."""
        cfg = self.cfg
        smooth = _smooth(terrain_height, cfg.grade_smoothing_m / cfg.sample_step_m)
        mean = terrain_height.mean()
        self.grade = mean + cfg.grade_follow * (smooth - mean)

    def query(self, xy: np.ndarray, reach: float = np.inf) -> TrailQuery:
        """Nearest centreline point of each (x, y) row: arc length, lateral offset, curvature.

        Points farther than ``reach`` from the trail (a much faster query) get ``reach`` as
        lateral offset, zero curvature and the arc length of the trail point at their x.
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        dist, k = np.full(len(xy), np.inf), np.zeros(len(xy), dtype=np.int64)
        # the trail is a graph y(x) of slope <= tan(max_heading): no point of it is nearer
        # than the vertical gap times cos(max_heading)
        gap = np.abs(xy[:, 1] - np.interp(xy[:, 0], self.xy[:, 0], self.xy[:, 1]))
        todo = np.flatnonzero(gap * np.cos(np.radians(self.cfg.max_heading_deg)) <= reach)
        for lo in range(0, len(todo), _CHUNK):
            rows = todo[lo : lo + _CHUNK]
            dist[rows], k[rows] = self._nearest(xy[rows], reach)
        near = dist <= reach
        s = np.interp(xy[:, 0], self.xy[:, 0], self.s)
        lateral = np.full(len(xy), reach)
        curvature = np.zeros(len(xy))
        kn = k[near]
        rel = xy[near] - self.xy[kn]
        s[near] = self.s[kn] + np.einsum("ij,ij->i", rel, self.tangent[kn])
        lateral[near] = np.einsum("ij,ij->i", rel, self.normal[kn])
        curvature[near] = self.curvature[kn]
        return TrailQuery(s, lateral, curvature)

    def _nearest(self, xy: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
        """Distance to and index of the nearest sample (inf where none is within reach)."""
        xs = self.xy[:, 0]
        last = len(xs) - 1
        rows = np.arange(len(xy))
        same_x = np.clip(np.searchsorted(xs, xy[:, 0]), 0, last)
        bound = np.minimum(np.linalg.norm(xy - self.xy[same_x], axis=1), reach)
        lo = np.searchsorted(xs, xy[:, 0] - bound, side="left")
        hi = np.searchsorted(xs, xy[:, 0] + bound, side="right")
        width = max(int((hi - lo).max(initial=1)), 1)
        cand = lo[:, None] + np.arange(width)
        d2 = ((xy[:, None, :] - self.xy[np.minimum(cand, last)]) ** 2).sum(axis=-1)
        d2[cand >= hi[:, None]] = np.inf
        best = d2.argmin(axis=1)
        return np.sqrt(d2[rows, best]), np.minimum(cand[rows, best], last)

    def index(self, s: np.ndarray | float) -> np.ndarray:
        """Sample index nearest to arc length ``s``."""
        i = np.rint((np.asarray(s) - self.s[0]) / self.cfg.sample_step_m).astype(np.int64)
        return np.clip(i, 0, len(self.s) - 1)

    def point(self, s: float) -> tuple[np.ndarray, float]:
        """Centreline (x, y) and heading at arc length ``s`` (linear between samples)."""
        f = (s - self.s[0]) / self.cfg.sample_step_m
        i = int(np.clip(np.floor(f), 0, len(self.s) - 2))
        t = f - i
        xy = self.xy[i] * (1 - t) + self.xy[i + 1] * t
        heading = self.heading[i] * (1 - t) + self.heading[i + 1] * t
        return xy, float(heading)

    def grade_at(self, s: np.ndarray) -> np.ndarray:
        """Trail surface height at arc lengths ``s`` (interpolated)."""
        if self.grade is None:
            raise RuntimeError("Trail.set_grade must run before grade_at")
        return np.interp(s, self.s, self.grade)
