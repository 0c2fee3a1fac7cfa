"""``TraversabilityMap``: a scored frame's points into the rolling grid, and its figures."""

from __future__ import annotations

import time

import numpy as np

from online_trav.config import MappingConfig
from online_trav.frames import Calibration, Frame
from online_trav.mapping.grid import RollingGrid
from online_trav.mapping.points import ScoredPoints, label_scores, scored_points
from online_trav.mapping.truth import GridTruth, GroundTruthOnGround


class TraversabilityMap:
    """The grid the session keeps (``mapping``); with ``truth`` (a source's ground truth on
    the ground) it also counts each cell's figures as it leaves the grid."""

    def __init__(
        self,
        settings: MappingConfig,
        ground_z: float,
        truth: GroundTruthOnGround | None = None,
        bins: int = 100000,
    ) -> None:
        self.settings = settings
        self.ground_z = ground_z  # the wheels' ground in the LiDAR frame (vehicle.ground_z)
        self.grid = RollingGrid(settings.cell_m, settings.cells)
        self.truth = (
            GridTruth(truth, settings.cell_m, settings.truth_samples, bins)
            if truth is not None
            else None
        )
        self.update_ms: list[float] = []
        self.frames = 0
        self.points = 0
        self._closed = False
        self._align: np.ndarray | None = None  # the last frame's odometry frame in the world

    def image(self, frame: Frame, score: np.ndarray | None) -> np.ndarray | None:
        """What the frame's points take their value from (``mapping.fuse``)."""
        if self.settings.fuse == "ground_truth_labels":
            return None if frame.gt_mask is None else label_scores(frame.gt_mask)
        return score

    def update(
        self, frame: Frame, score: np.ndarray | None, T_world_lidar: np.ndarray | None
    ) -> ScoredPoints | None:
        """Move the grid to the frame's pose and fuse its scored points (None when the
        frame has no pose, score, scan or calibration: the grid stays as it was)."""
        image = self.image(frame, score)
        if T_world_lidar is None or image is None:
            return None
        began = time.perf_counter()
        left = self.grid.follow(T_world_lidar[:2, 3])
        reach = fused_range_m(frame.calibration, self.ground_z, self.settings.max_footprint_m)
        points = scored_points(frame, image, T_world_lidar, self.settings.min_range_m, reach)
        if points is not None:
            self.points += self.grid.add(points.world, points.score, points.weight)
        self.update_ms.append((time.perf_counter() - began) * 1e3)
        self.frames += 1
        if self.truth is not None and not self._closed:  # outside the update's time
            self._align = _alignment(frame, T_world_lidar)
            self.truth.count(left, self._align)
        return points

    def close(self) -> None:
        """Count the cells still in the grid (once: they are handed over and cleared)."""
        if self.truth is not None and not self._closed:
            self.truth.count(self.grid.known(), self._align)
        self._closed = True

    def summary(self) -> dict:
        s = self.settings
        out = {
            "fuse": s.fuse,
            "cell_m": s.cell_m,
            "extent_m": s.extent_m,
            "frames": self.frames,
            "points": self.points,
            "known_cells": int((self.grid.weight > 0).sum()),
        }
        if self.update_ms:
            ms = np.asarray(self.update_ms)
            out["update_ms"] = {
                "p50": round(float(np.percentile(ms, 50)), 3),
                "p95": round(float(np.percentile(ms, 95)), 3),
            }
        if self.truth is not None:
            out["ground_truth"] = self.truth.figures()
        return out


def fused_range_m(
    calib: Calibration | None, ground_z: float, footprint_m: float | None
) -> float | None:
    """The range at which one pixel row of the camera spans ``footprint_m`` of flat ground,
    range^2 / (height x fy) (None: no limit, or no camera above the ground)."""
    if calib is None or footprint_m is None:
        return None
    R, t = calib.T_cam_lidar[:3, :3], calib.T_cam_lidar[:3, 3]
    height = float((-R.T @ t)[2]) - ground_z  # the camera centre above the wheels' ground
    if height <= 0:
        return None
    return float(np.sqrt(footprint_m * height * calib.K[1, 1]))


def _alignment(frame: Frame, T_world_lidar: np.ndarray) -> np.ndarray | None:
    """Where the odometry frame lies in the world at this frame: its ground-truth pose
    times the inverse of its odometry pose (None without a ground-truth pose)."""
    if frame.gt_pose is None:
        return None
    return frame.gt_pose @ np.linalg.inv(T_world_lidar)
