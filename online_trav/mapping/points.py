"""A frame's LiDAR points and the score of the pixel each one projects to."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from online_trav.frames import IGNORE, Frame


@dataclass
class ScoredPoints:
    """Points that project into the image with a finite score: LiDAR frame (N x 3),
    odometry frame (N x 3), score (N,) and fusion weight (N,)."""

    lidar: np.ndarray
    world: np.ndarray
    score: np.ndarray
    weight: np.ndarray


def label_scores(gt_mask: np.ndarray) -> np.ndarray:
    """A ground-truth mask as a score map: 1 and 0 as they are, 255 (the border band) NaN,
    so that its pixels give their points no score."""
    score = gt_mask.astype(np.float32)
    score[gt_mask == IGNORE] = np.nan
    return score


def scored_points(
    frame: Frame,
    score: np.ndarray,
    T_world_lidar: np.ndarray,
    min_range_m: float,
    max_range_m: float | None = None,
) -> ScoredPoints | None:
    """The frame's returns that its camera sees, each with the score of its pixel and the
    weight 1 / max(range, ``min_range_m``); None without a scan or a calibration. Returns
    beyond ``max_range_m`` are left out (``MappingConfig.max_footprint_m`` says why).

    Every return is used as it is, ground or not: a return on a tree trunk, a bush or a
    canopy takes the (low) score of the pixel it lies on and lands in the cell below it,
    which is what a planner should see there (the ground truth on the ground is taken from
    above for the same reason, ``truth.GroundTruthOnGround``). No ground segmentation, no
    height band: the returns the camera sees are the cells it scored. Pixels with a
    non-finite score (a mask's 255 band, see ``label_scores``) give their points none."""
    calib = frame.calibration
    if not frame.has_scan or calib is None:
        return None
    xyz = frame.scan[:, :3]
    uv, _, idx = calib.project(xyz)
    if max_range_m is not None:  # on the returns in view only: a scan is mostly out of it
        seen = xyz[idx].astype(np.float64)
        near = np.einsum("ij,ij->i", seen, seen) <= max_range_m**2
        uv, idx = uv[near], idx[near]
    h, w = score.shape
    # the score map may be at another size than the calibrated image
    cols = np.minimum((uv[:, 0] * (w / calib.width)).astype(np.int64), w - 1)
    rows = np.minimum((uv[:, 1] * (h / calib.height)).astype(np.int64), h - 1)
    values = score[rows, cols]
    keep = np.isfinite(values)
    idx, values = idx[keep], values[keep].astype(np.float32)
    lidar = xyz[idx].astype(np.float64)
    world = lidar @ T_world_lidar[:3, :3].T + T_world_lidar[:3, 3]
    ranges = np.linalg.norm(lidar, axis=1)
    weight = (1.0 / np.maximum(ranges, min_range_m)).astype(np.float32)
    return ScoredPoints(lidar, world, values, weight)
