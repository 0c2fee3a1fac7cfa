"""Positives grown to the image segments they mostly cover.

The wheel strips label the middle of the ground the vehicle drove on, never its margins,
so the labeled pixels of a row are the centre of a surface whose sides look the same and
stay unlabeled: a learner then ranks by where a pixel lies against the strip, not by what
it shows. Growing each strip to the colour segments (Felzenszwalb's graph segmentation) it
covers for the most part labels the rest of that surface, as Wild Visual Navigation
spreads footprints over superpixels. Segments are made at a reduced size, for speed.
Colour alone lets a strip leak onto an obstacle of the road's colour (a dark car on dark
asphalt), so where the LiDAR sees a segment rise above the ground the wheels drove on, the
segment is not grown.
"""

from __future__ import annotations

import cv2
import numpy as np

from online_trav.config import SegmentsConfig
from online_trav.frames import IGNORE, Calibration


def segment_labels(image: np.ndarray, cfg: SegmentsConfig) -> np.ndarray:
    """H x W segment ids of an RGB image, segmented at ``cfg.downscale`` of its size."""
    from skimage.segmentation import felzenszwalb

    h, w = image.shape[:2]
    small = image
    if cfg.downscale != 1.0:
        size = (max(1, round(w * cfg.downscale)), max(1, round(h * cfg.downscale)))
        small = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    ids = felzenszwalb(small, scale=cfg.scale, sigma=cfg.sigma, min_size=cfg.min_size)
    if ids.shape != (h, w):
        ids = cv2.resize(ids.astype(np.int32), (w, h), interpolation=cv2.INTER_NEAREST)
    return ids


def lidar_pixels(
    xyz: np.ndarray, calibration: Calibration, contacts: np.ndarray, max_height_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """(pixels a LiDAR return projects to, those whose return lies more than
    ``max_height_m`` above the plane fitted to the wheel contacts), as H x W masks."""
    h, w = calibration.height, calibration.width
    hit, raised = np.zeros(h * w, bool), np.zeros(h * w, bool)
    uv, _, idx = calibration.project(xyz)
    if len(contacts) < 3 or not len(idx):
        return hit.reshape(h, w), raised.reshape(h, w)
    design = np.c_[contacts[:, :2], np.ones(len(contacts))]
    plane = np.linalg.lstsq(design, contacts[:, 2], rcond=None)[0]
    points = xyz[idx]
    height = points[:, 2] - np.c_[points[:, :2], np.ones(len(points))] @ plane
    pixel = uv[:, 1].astype(np.int64) * w + uv[:, 0].astype(np.int64)
    hit[pixel] = True
    raised[pixel[height > max_height_m]] = True
    return hit.reshape(h, w), raised.reshape(h, w)


def _lidar_counts(
    flat_ids: np.ndarray, lidar: tuple[np.ndarray, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Per segment id (flattened ids), its LiDAR-hit pixels and the raised ones among them."""
    count = int(flat_ids.max()) + 1
    hit = np.bincount(flat_ids, weights=lidar[0].ravel(), minlength=count)
    raised = np.bincount(flat_ids, weights=lidar[1].ravel(), minlength=count)
    return hit, raised


def trim_raised_segments(
    mask: np.ndarray, lidar: tuple[np.ndarray, np.ndarray], ids: np.ndarray, share: float
) -> int:
    """Unmark, in place, the positives of every segment whose LiDAR-hit pixels are at least
    ``share`` raised: a strip drawn where the path runs behind a low rock or log covers
    the top of it in the picture, and the LiDAR's occlusion test, between two beams,
    misses it. Returns how many pixels were unmarked."""
    hit, raised = _lidar_counts(ids.ravel(), lidar)
    standing = (hit > 0) & (raised >= share * hit)
    removed = standing[ids] & (mask == 1)
    mask[removed] = 0
    return int(removed.sum())


def grow_to_segments(
    image: np.ndarray,
    mask: np.ndarray,
    cfg: SegmentsConfig,
    lidar: tuple[np.ndarray, np.ndarray] | None = None,
    ids: np.ndarray | None = None,
) -> int:
    """Mark positive, in place, the unlabeled pixels of every segment whose valid pixels are
    at least ``cfg.min_positive_fraction`` positive and, given ``lidar`` (``lidar_pixels``),
    whose LiDAR-hit pixels are at most ``cfg.max_raised_share`` raised; returns how many
    pixels were added. ``ids``: the image's ``segment_labels``, where already made."""
    ids = (segment_labels(image, cfg) if ids is None else ids).ravel()
    flat = mask.ravel()
    count = int(ids.max()) + 1
    positive = np.bincount(ids, weights=flat == 1, minlength=count)
    valid = np.bincount(ids, weights=flat != IGNORE, minlength=count)
    grown = positive >= cfg.min_positive_fraction * np.maximum(valid, 1)
    if lidar is not None:
        hit, raised = _lidar_counts(ids, lidar)
        grown &= raised <= cfg.max_raised_share * hit
    added = grown[ids].reshape(mask.shape) & (mask == 0)
    mask[added] = 1  # by index, so that a non-contiguous mask is written too
    return int(added.sum())
