"""Occlusion of contact points by the labelled frame's own LiDAR returns.

A contact point the LiDAR could not see (the trail bends behind a rock, a car stands in
between) must not become a positive pixel: the pixel shows the occluder. In spherical
coordinates, a point is occluded when returns just above its line of sight are nearer than
it. Only returns above are compared because on open ground the returns just below the line
of sight are the nearer ground in front of the point, which does not hide it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from online_trav.config import OcclusionConfig


def spherical(xyz: np.ndarray) -> np.ndarray:
    """Range, azimuth and elevation (radians) of points (N x >=3): an N x 3 array."""
    x, y, z = (np.asarray(xyz[:, i], dtype=np.float64) for i in range(3))
    horizontal = np.hypot(x, y)
    return np.stack([np.hypot(horizontal, z), np.arctan2(y, x), np.arctan2(z, horizontal)], 1)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class Region:
    """The angular box and range spanned by the contact points, where occluders can be.

    Azimuths are taken relative to ``azimuth_ref`` (the contacts' mean direction) so that a
    strip crossing the LiDAR's +-180 degree seam stays one box.
    """

    azimuth_ref: float
    azimuth: tuple[float, float]
    elevation: tuple[float, float]
    range_min: float
    range_max: float

    @classmethod
    def around(cls, contacts: np.ndarray, config: OcclusionConfig) -> Region:
        """Region of contacts (M x 3, spherical) with the configured margins."""
        ref = float(np.arctan2(np.sin(contacts[:, 1]).sum(), np.cos(contacts[:, 1]).sum()))
        az = _wrap(contacts[:, 1] - ref)
        margin = np.radians(config.roi_margin_deg)
        window = np.radians(config.elevation_window_deg)
        return cls(
            azimuth_ref=ref,
            azimuth=(float(az.min() - margin), float(az.max() + margin)),
            elevation=(
                float(contacts[:, 2].min() - margin),
                float(contacts[:, 2].max() + window + margin),
            ),
            range_min=config.min_range_m,
            range_max=float(contacts[:, 0].max() + config.roi_margin_m),
        )

    def relative(self, points: np.ndarray) -> np.ndarray:
        """Spherical points with azimuth relative to the region's reference direction."""
        out = points.copy()
        out[:, 1] = _wrap(points[:, 1] - self.azimuth_ref)
        return out

    def select(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Indices of the points (N x >=3, Cartesian) inside the region and their spherical
        coordinates (relative azimuth). A cheap Cartesian test on range and azimuth comes
        first, so the trigonometry runs only on the few points near the contacts."""
        x, y, z = (xyz[:, i] for i in range(3))
        sq = x * x + y * y + z * z
        near = (sq >= self.range_min**2) & (sq <= self.range_max**2)
        lo, hi = self.azimuth
        if hi - lo < np.pi:
            c, s = np.cos(self.azimuth_ref), np.sin(self.azimuth_ref)
            u, v = c * x + s * y, c * y - s * x
            near &= (np.sin(hi) * u - np.cos(hi) * v >= 0) & (np.cos(lo) * v - np.sin(lo) * u >= 0)
        idx = np.flatnonzero(near)
        points = self.relative(spherical(xyz[idx]))
        rho, az, el = points.T
        inside = (
            (rho >= self.range_min) & (rho <= self.range_max)
            & (az >= lo) & (az <= hi)
            & (el >= self.elevation[0]) & (el <= self.elevation[1])
        )
        return idx[inside], points[inside]


def occluded(
    contacts: np.ndarray, returns: np.ndarray, region: Region, config: OcclusionConfig
) -> np.ndarray:
    """Mask (M,) of the contacts (M x 3) hidden by the returns (N x 3), both spherical with
    azimuths relative to ``region``. A direction without returns is not evidence of an
    occluder: such contacts (below the lowest laser, for one) count as visible."""
    d_az = np.radians(config.azimuth_bin_deg)
    d_el = np.radians(config.elevation_bin_deg)
    n_az = int(np.floor((region.azimuth[1] - region.azimuth[0]) / d_az)) + 1
    n_el = int(np.floor((region.elevation[1] - region.elevation[0]) / d_el)) + 1
    grid = np.full(n_az * n_el, np.inf)
    if len(returns):
        ia = ((returns[:, 1] - region.azimuth[0]) // d_az).astype(np.int64).clip(0, n_az - 1)
        ie = ((returns[:, 2] - region.elevation[0]) // d_el).astype(np.int64).clip(0, n_el - 1)
        np.minimum.at(grid, ia * n_el + ie, returns[:, 0])
    grid = grid.reshape(n_az, n_el)
    ca = ((contacts[:, 1] - region.azimuth[0]) // d_az).astype(np.int64).clip(0, n_az - 1)
    ce = ((contacts[:, 2] - region.elevation[0]) // d_el).astype(np.int64)
    steps = np.arange(int(np.ceil(config.elevation_window_deg / config.elevation_bin_deg)) + 1)
    rows = (ce[:, None] + steps[None, :]).clip(0, n_el - 1)
    nearest = grid[ca[:, None], rows].min(axis=1)
    rho = contacts[:, 0]
    return nearest < rho - (config.tolerance_m + config.tolerance_rel * rho)
