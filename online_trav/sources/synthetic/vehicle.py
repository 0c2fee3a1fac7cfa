"""The vehicle: drives the trail at constant speed, resting on its wheels.

It keeps to the centreline except where a hazard lies on the trail: there its path takes
the lateral offset the hazards give (``hazards.HazardField.offset``), and its heading turns
with the path.

Pitch and roll come from a plane through the terrain heights under the four wheels
(``config.vehicle``, the geometry the labeler uses), so the wheel contact points the labeler
computes from a pose lie on the rendered ground.
"""

from __future__ import annotations

import numpy as np

from online_trav.config import VehicleConfig
from online_trav.sources.synthetic.terrain import Terrain


def _rotation(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Rz(yaw) @ Ry(pitch) @ Rx(roll), stacked (n x 3 x 3)."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    r = np.empty((len(yaw), 3, 3))
    r[:, 0] = np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], 1)
    r[:, 1] = np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], 1)
    r[:, 2] = np.stack([-sp, cp * sr, cp * cr], 1)
    return r


class Route:
    """Poses ``T_sim_lidar`` along the trail (sim frame: the world's own x, y, z-up axes)."""

    def __init__(
        self, vehicle: VehicleConfig, terrain: Terrain, speed_mps: float, offset: np.ndarray
    ) -> None:
        self.vehicle = vehicle
        self.terrain = terrain
        self.trail = trail = terrain.trail
        self.speed = speed_mps
        # the path at each trail sample: the centreline moved sideways by ``offset``, heading
        # along its tangent t (1 - curvature offset) + offset' n
        self.xy = trail.xy + offset[:, None] * trail.normal
        slope = np.gradient(offset, trail.cfg.sample_step_m)
        self.heading = trail.heading + np.arctan2(slope, 1.0 - trail.curvature * offset)
        half = vehicle.track_width / 2
        self._wheels = np.array(
            [
                [vehicle.front_axle_x, half],
                [vehicle.front_axle_x, -half],
                [vehicle.rear_axle_x, half],
                [vehicle.rear_axle_x, -half],
            ]
        )
        self._fit = np.linalg.pinv(np.concatenate([np.ones((4, 1)), self._wheels], 1))

    def poses(self, times: np.ndarray) -> np.ndarray:
        """T_sim_lidar (n x 4 x 4) at each time in seconds from the start."""
        times = np.atleast_1d(np.asarray(times, dtype=np.float64))
        s = self.speed * times
        f = np.interp(s, self.trail.s, np.arange(len(self.trail.s)))
        i = np.clip(np.floor(f).astype(np.int64), 0, len(self.trail.s) - 2)
        w = (f - i)[:, None]
        xy = self.xy[i] * (1 - w) + self.xy[i + 1] * w
        yaw = self.heading[i] * (1 - w[:, 0]) + self.heading[i + 1] * w[:, 0]
        c, sn = np.cos(yaw), np.sin(yaw)
        wx = xy[:, None, 0] + c[:, None] * self._wheels[:, 0] - sn[:, None] * self._wheels[:, 1]
        wy = xy[:, None, 1] + sn[:, None] * self._wheels[:, 0] + c[:, None] * self._wheels[:, 1]
        z = self.terrain.height(np.stack([wx.ravel(), wy.ravel()], 1)).reshape(-1, 4)
        a, b, cc = (z @ self._fit.T).T
        rot = _rotation(yaw, -np.arctan(b), np.arctan(cc))
        out = np.tile(np.eye(4), (len(times), 1, 1))
        out[:, :3, :3] = rot
        out[:, :3, 3] = np.stack([xy[:, 0], xy[:, 1], a], 1) - rot[:, :, 2] * self.vehicle.ground_z
        return out
