"""Spinning multi-beam LiDAR, ray-cast against the same world as the camera.

The head turns once per ``sweep_s``, starting behind the vehicle so that it faces forward
(where the camera looks) at mid-sweep, which is the frame's time and pose. The vehicle moves
during the sweep: each column is cast from the pose at its own time and its points are
given in the sensor frame of that moment, as a real scanner reports them (so deskewing with
the per-point times is meaningful). Point times are seconds since the sweep's start.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from online_trav.config import SyntheticConfig, SynthPresetConfig
from online_trav.sources.synthetic import materials as mat
from online_trav.sources.synthetic.world import Hits, World


@dataclass
class Scan:
    points: np.ndarray
    """N x 4 float32: x, y, z in the sensor frame at capture time, intensity in [0, 1]."""
    times: np.ndarray
    """N float64 seconds since the sweep's start, in [0, sweep_s)."""
    material: np.ndarray
    """N material ids (AIR for airborne returns)."""
    slope_ok: np.ndarray
    """N bools: the surface hit is no steeper than the ground rule allows."""


class Lidar:
    def __init__(self, full_cfg: SyntheticConfig) -> None:
        self.cfg = cfg = full_cfg.lidar
        self.reflectivity = np.zeros(256)
        """Per material code (SKY and AIR included, at 0)."""
        self.reflectivity[: len(mat.NAMES)] = mat.table(full_cfg, "reflectivity")
        elev = np.radians(np.linspace(cfg.fov_down_deg, cfg.fov_up_deg, cfg.beams))
        az = np.pi - 2 * np.pi * np.arange(cfg.azimuth_steps) / cfg.azimuth_steps
        ce = np.cos(elev)[None, :]
        self.dirs = np.stack(
            [
                ce * np.cos(az)[:, None],
                ce * np.sin(az)[:, None],
                np.broadcast_to(np.sin(elev)[None, :], (len(az), len(elev))),
            ],
            axis=-1,
        )
        """azimuth_steps x beams x 3 unit beam directions in the sensor frame."""
        self.column_times = np.arange(cfg.azimuth_steps) * cfg.sweep_s / cfg.azimuth_steps

    def scan(
        self,
        world: World,
        poses_at: Callable[[np.ndarray], np.ndarray],
        frame_time: float,
        preset: SynthPresetConfig,
        rng: np.random.Generator,
        max_slope_cos: float,
    ) -> Scan:
        """One sweep centred on ``frame_time``; ``poses_at(times)`` gives T_sim_lidar."""
        c = self.cfg
        steps, beams = self.dirs.shape[:2]
        poses = poses_at(frame_time - c.sweep_s / 2 + self.column_times)
        origins = np.repeat(poses[:, :3, 3], beams, axis=0)
        local = self.dirs.reshape(-1, 3)
        dirs = np.einsum("kij,kbj->kbi", poses[:, :3, :3], self.dirs).reshape(-1, 3)
        hits: Hits = world.cast(origins, dirs)
        r = hits.t + rng.normal(0.0, c.range_noise_m, len(hits.t))
        material = hits.material.copy()
        keep = hits.hit & (r >= c.min_range_m) & (r <= c.max_range_m)
        keep &= rng.random(len(r)) >= preset.lidar_dropout
        keep &= ~((material == mat.ID["water"]) & (rng.random(len(r)) < c.water_dropout))
        air = rng.random(len(r)) < preset.airborne_fraction
        air_r = rng.uniform(*c.airborne_range_m, len(r))
        air &= ~keep | (air_r < r)
        r = np.where(air, air_r, r)
        material[air] = mat.AIR
        keep |= air
        cos_inc = np.abs(np.einsum("ij,ij->i", hits.normal, dirs))
        intensity = self.reflectivity[material] * cos_inc * preset.intensity_scale
        intensity = np.where(air, c.airborne_intensity, intensity)
        intensity += rng.normal(0.0, c.intensity_noise, len(r))
        xyz = local[keep] * r[keep, None]
        pts = np.concatenate([xyz, np.clip(intensity[keep], 0, 1)[:, None]], 1)
        times = np.repeat(self.column_times, beams)[keep]
        slope_ok = (hits.normal[:, 2] >= max_slope_cos)[keep] & ~air[keep]
        return Scan(pts.astype(np.float32), times, material[keep], slope_ok)
