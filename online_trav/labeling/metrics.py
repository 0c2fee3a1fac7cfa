"""Checks of labels against what is known to be true: ground-truth masks where a source
has them, and the LiDAR's own height above the ground where it has not (KITTI)."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from online_trav._open3d import import_open3d
from online_trav.frames import Calibration, LabeledFrame
from online_trav.labeling.projection import POSITIVE

TRAVERSABLE, NON_TRAVERSABLE = 1, 0


def positive_counts(pu_mask: np.ndarray, gt_mask: np.ndarray) -> tuple[int, int, int]:
    """True positives, false positives and false negatives of the positive pixels against a
    ground-truth mask (1 traversable, 0 not, 255 ignore: those pixels are not counted)."""
    if pu_mask.shape != gt_mask.shape:
        raise ValueError(f"PU mask {pu_mask.shape} and ground truth {gt_mask.shape} differ")
    positive = pu_mask == POSITIVE
    tp = int(np.count_nonzero(positive & (gt_mask == TRAVERSABLE)))
    fp = int(np.count_nonzero(positive & (gt_mask == NON_TRAVERSABLE)))
    fn = int(np.count_nonzero(~positive & (gt_mask == TRAVERSABLE)))
    return tp, fp, fn


def precision_recall(tp: int, fp: int, fn: int) -> tuple[float | None, float | None]:
    """Precision and recall, None where undefined (no positive pixel, no traversable pixel)."""
    precision = tp / (tp + fp) if tp + fp else None
    recall = tp / (tp + fn) if tp + fn else None
    return precision, recall


def ground_heights(
    xyz: np.ndarray, ground_z: float, band_m: float, distance_m: float, iterations: int
) -> np.ndarray:
    """Height of each point above the ground plane, fitted by RANSAC to the points within
    ``band_m`` of the expected ground height (a level sensor's ground can be tilted)."""
    o3d = import_open3d()
    candidates = xyz[np.abs(xyz[:, 2] - ground_z) < band_m, :3].astype(np.float64)
    if len(candidates) < 3:
        raise ValueError(f"no ground returns within {band_m} m of z = {ground_z} m")
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(candidates))
    (a, b, c, d), _ = cloud.segment_plane(distance_m, 3, iterations)
    sign = 1.0 if c > 0 else -1.0
    return sign * (xyz[:, :3] @ np.array([a, b, c]) + d) / np.linalg.norm([a, b, c])


def above_ground_positives(
    pu_mask: np.ndarray, calibration: Calibration, xyz: np.ndarray, heights: np.ndarray,
    threshold_m: float,
) -> tuple[int, int]:
    """Of the positive pixels that a LiDAR point projects to, how many have their nearest such
    point more than ``threshold_m`` above the ground: (above, hit positive pixels)."""
    uv, depth, idx = calibration.project(xyz)
    pixel = uv[:, 1].astype(np.int64) * calibration.width + uv[:, 0].astype(np.int64)
    order = np.lexsort((depth, pixel))
    first = np.r_[True, pixel[order][1:] != pixel[order][:-1]]
    nearest, pixels = idx[order][first], pixel[order][first]
    positive = pu_mask.ravel()[pixels] == POSITIVE
    return int(np.count_nonzero(heights[nearest][positive] > threshold_m)), int(positive.sum())


def above_ground_share(
    labels: Iterable[LabeledFrame], ground_z: float, threshold_m: float = 0.3,
    band_m: float = 0.3, distance_m: float = 0.05, iterations: int = 200,
) -> dict:
    """Over labels with scans: the share of LiDAR-hit positive pixels whose nearest point is
    more than ``threshold_m`` above the frame's fitted ground plane (0: nothing on obstacles).
    The defaults are the issue's acceptance check: "clearly above" is 0.3 m; the plane is
    fitted to returns within 0.3 m of the expected ground, 5 cm RANSAC inliers."""
    above = hit = frames = 0
    for labeled in labels:
        frame = labeled.frame
        if not frame.has_scan or not (labeled.pu_mask == POSITIVE).any():
            continue
        xyz = frame.scan[:, :3]
        heights = ground_heights(xyz, ground_z, band_m, distance_m, iterations)
        a, n = above_ground_positives(labeled.pu_mask, frame.calibration, xyz, heights, threshold_m)
        above, hit, frames = above + a, hit + n, frames + 1
    return {"frames": frames, "hit_positive_pixels": hit, "above_ground": above,
            "share": above / hit if hit else None}
