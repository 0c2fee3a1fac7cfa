"""The pinhole camera: intrinsics from the field of view, extrinsics to the LiDAR, pixel rays.

The calibration it reports is the one it renders with: pixel (u, v) is the ray through
(u + 0.5, v + 0.5), which ``Calibration.project`` maps back into that pixel.
"""

from __future__ import annotations

import numpy as np

from online_trav.config import SynthCameraConfig
from online_trav.frames import Calibration


class Camera:
    def __init__(self, cfg: SynthCameraConfig) -> None:
        self.cfg = cfg
        h, w = cfg.height, cfg.width
        f = (w / 2) / np.tan(np.radians(cfg.hfov_deg) / 2)
        self.K = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]])
        pitch = np.radians(cfg.pitch_deg)
        c, s = np.cos(pitch), np.sin(pitch)
        # camera axes (x right, y down, z forward) expressed in the LiDAR frame
        rot = np.stack([[0.0, -1.0, 0.0], [-s, 0.0, -c], [c, 0.0, -s]], axis=1)
        self.T_lidar_cam = np.eye(4)
        self.T_lidar_cam[:3, :3] = rot
        self.T_lidar_cam[:3, 3] = cfg.position_m
        self.T_cam_lidar = np.linalg.inv(self.T_lidar_cam)
        v, u = np.meshgrid(np.arange(h) + 0.5, np.arange(w) + 0.5, indexing="ij")
        pix = np.stack([u.ravel(), v.ravel(), np.ones(h * w)], 1)
        rays = pix @ np.linalg.inv(self.K).T
        self.rays_cam = rays / np.linalg.norm(rays, axis=1, keepdims=True)

    @property
    def calibration(self) -> Calibration:
        return Calibration(self.K, self.T_cam_lidar, (self.cfg.height, self.cfg.width))

    def rays(self, T_sim_lidar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Origin (3,) and unit directions (H*W x 3, row-major) of the pixel rays in sim."""
        T = T_sim_lidar @ self.T_lidar_cam
        return T[:3, 3], np.einsum("ij,kj->ki", T[:3, :3], self.rays_cam)
