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

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from online_trav.config import GroundConfig, SegmentsConfig
from online_trav.frames import IGNORE, Calibration, Frame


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


def _heights_above(points: np.ndarray, contacts: np.ndarray) -> np.ndarray:
    """Heights (m) of points above the plane fitted to the wheel contacts (K >= 3 x 3)."""
    design = np.c_[contacts[:, :2], np.ones(len(contacts))]
    plane = np.linalg.lstsq(design, contacts[:, 2], rcond=None)[0]
    return points[:, 2] - np.c_[points[:, :2], np.ones(len(points))] @ plane


def project_scan(xyz: np.ndarray, calibration: Calibration) -> tuple[np.ndarray, np.ndarray]:
    """(the returns in front of the camera and inside the image, N x 3 float64; the pixel
    (column, row) each projects to, N x 2 int64): projected once for the LiDAR tests of a
    frame (``lidar_pixels``, ``level_segments``)."""
    uv, _, idx = calibration.project(xyz)
    return xyz[idx].astype(np.float64), uv.astype(np.int64)


def lidar_pixels(
    scan: tuple[np.ndarray, np.ndarray],
    shape: tuple[int, int],
    contacts: np.ndarray,
    max_height_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(pixels a LiDAR return of ``scan`` (``project_scan``) projects to, those whose return
    lies more than ``max_height_m`` above the plane fitted to the wheel contacts), as
    ``shape`` (H x W) masks."""
    h, w = shape
    hit, raised = np.zeros(h * w, bool), np.zeros(h * w, bool)
    points, uv = scan
    if len(contacts) < 3 or not len(points):
        return hit.reshape(h, w), raised.reshape(h, w)
    height = _heights_above(points, contacts)
    pixel = uv[:, 1] * w + uv[:, 0]
    hit[pixel] = True
    raised[pixel[height > max_height_m]] = True
    return hit.reshape(h, w), raised.reshape(h, w)


def _lidar_counts(
    flat_ids: np.ndarray, lidar: tuple[np.ndarray, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Per segment id (flattened ids), its LiDAR-hit pixels and the raised ones among them."""
    count = int(flat_ids.max()) + 1
    # over the few hit pixels, not weights over the whole image (an eighth of the time)
    hit = np.bincount(flat_ids[np.flatnonzero(lidar[0])], minlength=count)
    raised = np.bincount(flat_ids[np.flatnonzero(lidar[1])], minlength=count)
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


def _strip_covered(
    flat_ids: np.ndarray, mask: np.ndarray, fraction: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per segment id (flattened ids): whether its valid pixels are at least ``fraction``
    positive in ``mask``, and its positive pixels."""
    flat = mask.ravel()
    count = int(flat_ids.max()) + 1
    positive = np.bincount(flat_ids[flat == 1], minlength=count)
    valid = np.bincount(flat_ids[flat != IGNORE], minlength=count)
    return positive >= fraction * np.maximum(valid, 1), positive


def _not_raised(
    flat_ids: np.ndarray, lidar: tuple[np.ndarray, np.ndarray], share: float
) -> np.ndarray:
    """Per segment id (flattened ids), whether at most ``share`` of its LiDAR hits are raised."""
    hit, raised = _lidar_counts(flat_ids, lidar)
    return raised <= share * hit


def _mark_positive(mask: np.ndarray, grown: np.ndarray, flat_ids: np.ndarray) -> int:
    """Mark positive, in place, the unlabeled pixels of the ``grown`` segments; returns how
    many were added."""
    added = grown[flat_ids].reshape(mask.shape) & (mask == 0)
    mask[added] = 1  # by index, so that a non-contiguous mask is written too
    return int(added.sum())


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
    grown, _ = _strip_covered(ids, mask, cfg.min_positive_fraction)
    if lidar is not None:
        grown &= _not_raised(ids, lidar, cfg.max_raised_share)
    return _mark_positive(mask, grown, ids)


def level_segments(
    scan: tuple[np.ndarray, np.ndarray],
    contacts: np.ndarray,
    ids: np.ndarray,
    cfg: GroundConfig,
) -> np.ndarray:
    """Per segment id, whether the LiDAR (``scan``, ``project_scan``) sees it as ground the
    wheels could drive on: at
    least ``cfg.min_hits`` returns within ``cfg.max_range_m``, ``cfg.min_share`` of them
    within ``cfg.tolerance_m`` of the wheel contacts' plane, and the segment's own plane
    (least squares over its returns) no steeper than ``cfg.max_slope_deg`` and no rougher
    than ``cfg.max_roughness_m``: a bank beside a graded trail meets the wheels' height at
    its foot, and a rock field can lie level on average."""
    count = int(ids.max()) + 1
    points, uv = scan
    near = np.hypot(points[:, 0], points[:, 1]) <= cfg.max_range_m
    points, uv = points[near], uv[near]
    if len(contacts) < 3 or not len(points):
        return np.zeros(count, bool)
    seg = ids[uv[:, 1], uv[:, 0]]

    def total(values: np.ndarray) -> np.ndarray:
        return np.bincount(seg, weights=values, minlength=count)

    n = np.bincount(seg, minlength=count).astype(np.float64)
    on_level = total(np.abs(_heights_above(points, contacts)) <= cfg.tolerance_m)
    mean = np.stack([total(c) for c in points.T], 1) / np.maximum(n, 1)[:, None]
    x, y, z = (points - mean[seg]).T
    # a small ridge keeps returns along one ring (collinear) solvable: no tilt across it
    ridge = 1e-3 * np.maximum(n, 1)
    a = np.stack([total(x * x) + ridge, total(x * y), total(x * y), total(y * y) + ridge], 1)
    b = np.stack([total(x * z), total(y * z)], 1)
    tilt = np.linalg.solve(a.reshape(-1, 2, 2), b[..., None])[..., 0]
    residual = np.maximum(total(z * z) - (tilt * b).sum(1), 0.0) / np.maximum(n, 1)
    slope = np.degrees(np.arctan(np.hypot(tilt[:, 0], tilt[:, 1])))
    return (
        (n >= cfg.min_hits)
        & (on_level >= cfg.min_share * n)
        & (slope <= cfg.max_slope_deg)
        & (np.sqrt(residual) <= cfg.max_roughness_m)
    )


def row_pieces(ids: np.ndarray, bands: int) -> np.ndarray:
    """``ids`` with every segment cut at ``bands`` equal bands of image rows, so that the
    ground tests judge a segment piece by piece: a meadow is one segment from the bumper
    to the hills, and its near part can be ground where its far part is not."""
    band = (np.arange(ids.shape[0]) * bands // ids.shape[0])[:, None]
    return ids * bands + band


def _chromaticity(rgb: np.ndarray) -> np.ndarray:
    """rg chromaticity (r, g over r + g + b) of N x 3 colours: hue and saturation without
    the brightness that shadows change. One unit is added to each channel, so that black,
    whose hue is undefined, is grey."""
    shifted = rgb[:, :2] + 1.0
    return shifted / (rgb.sum(axis=1, keepdims=True) + 3.0)


def _segment_means(flat_ids: np.ndarray, image: np.ndarray, count: int) -> np.ndarray:
    """Per segment id (flattened ids), the mean of each of the image's three channels."""
    size = np.maximum(np.bincount(flat_ids, minlength=count), 1)
    channels = image.reshape(-1, 3).astype(np.float64).T
    return (
        np.stack([np.bincount(flat_ids, weights=c, minlength=count) for c in channels], 1)
        / size[:, None]
    )


class SegmentColours:
    """Each segment's mean colour, in RGB and in CIELAB, made on first use and kept: they
    depend on the image and its segments alone, so a frame's provisional and final labels
    can share them (the two means and the conversion took 2.4 ms of a label)."""

    def __init__(self, image: np.ndarray, ids: np.ndarray) -> None:
        self.image = image
        self.flat = ids.ravel()
        self.count = int(self.flat.max()) + 1

    @cached_property
    def rgb(self) -> np.ndarray:
        return _segment_means(self.flat, self.image, self.count)

    @cached_property
    def lab(self) -> np.ndarray:
        return _segment_means(self.flat, cv2.cvtColor(self.image, cv2.COLOR_RGB2LAB), self.count)


@dataclass
class FrameSegments:
    """What every label of a frame shares, made at its first: the image's segments (ids),
    their pieces by row band (``row_pieces``) and the pieces' colours, and the scan
    projected into the image. The segments were 26 of the 31 ms of a label."""

    ids: np.ndarray
    pieces: np.ndarray
    colours: SegmentColours
    scan: tuple[np.ndarray, np.ndarray]

    @classmethod
    def of(cls, frame: Frame, cfg: SegmentsConfig, row_bands: int) -> FrameSegments:
        ids = segment_labels(frame.image, cfg).astype(np.int32)
        pieces = row_pieces(ids, row_bands)
        scan = project_scan(frame.scan[:, :3], frame.calibration)
        return cls(ids, pieces, SegmentColours(frame.image, pieces), scan)


def _gaps(values: np.ndarray, rows: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """len(rows) x len(columns): the distance of values[row] from values[column]."""
    return np.linalg.norm(values[rows, None] - values[None, columns], axis=2)


def grow_to_ground(
    image: np.ndarray,
    mask: np.ndarray,
    level: np.ndarray,
    lidar: tuple[np.ndarray, np.ndarray],
    ids: np.ndarray,
    cfg: GroundConfig,
    segments: SegmentsConfig,
    colours: SegmentColours | None = None,
) -> int:
    """Mark positive, in place, the unlabeled pixels of every ``level`` segment
    (``level_segments``) with at most ``segments.max_raised_share`` of its LiDAR hits
    raised (``lidar_pixels``) whose mean colour lies within ``cfg.max_colour_distance``
    (CIELAB) and ``cfg.max_hue_gap`` (rg chromaticity, relative) of one reference: a
    segment the strips cover for the most part (``segments.min_positive_fraction``), that
    holds ``cfg.min_reference_share`` of the positives and whose colour is at least
    ``cfg.min_reference_chroma`` from grey. The ground the wheels drove on, seen on more of
    the ground around, where its colour can tell it. Returns how many pixels were added.
    ``colours``: the ``SegmentColours`` of ``image`` and ``ids``, where already made."""
    flat = ids.ravel()
    driven, positive = _strip_covered(flat, mask, segments.min_positive_fraction)
    # the colours of what the wheels mostly drove on, not of a sliver the strips graze
    reference = driven & (positive >= cfg.min_reference_share * max(1.0, positive.sum()))
    candidates = np.flatnonzero(
        level & ~driven & _not_raised(flat, lidar, segments.max_raised_share)
    )
    if not len(candidates) or not reference.any():
        return 0
    colours = colours or SegmentColours(image, ids)
    hue = _chromaticity(colours.rgb)
    chroma = np.linalg.norm(hue - 1 / 3, axis=1)  # distance from grey
    reference = np.flatnonzero(reference)
    reference = reference[chroma[reference] >= cfg.min_reference_chroma]
    if not len(reference):
        return 0
    near = _gaps(colours.lab, candidates, reference) <= cfg.max_colour_distance
    near &= _gaps(hue, candidates, reference) <= cfg.max_hue_gap * chroma[reference]
    grown = np.zeros(len(positive), bool)
    grown[candidates[near.any(axis=1)]] = True
    return _mark_positive(mask, grown, flat)
