"""Projection of the wheel strip into the image as a PU mask (1 positive, 0 unlabeled, 255
ignore).

The strip between the left and right wheel tracks is filled one quadrilateral per pair of
consecutive poses, so an occluded contact point breaks the strip instead of being bridged.
"""

from __future__ import annotations

import cv2
import numpy as np

from online_trav.config import LabelingConfig
from online_trav.frames import IGNORE, Calibration
from online_trav.labeling.contacts import LEFT, RIGHT

POSITIVE = 1


def blank_mask(image_size: tuple[int, int], config: LabelingConfig) -> np.ndarray:
    """An all-unlabeled mask with the configured margins outside the valid area set ignore."""
    height, width = image_size
    mask = np.full((height, width), IGNORE, dtype=np.uint8)
    top, bottom = round(config.ignore_top * height), round(config.ignore_bottom * height)
    left, right = round(config.ignore_left * width), round(config.ignore_right * width)
    mask[top : height - bottom, left : width - right] = 0
    return mask


def clip_near(polygon: np.ndarray, near: float) -> np.ndarray:
    """The part of a camera-frame polygon (K x 3) in front of the plane z = near
    (Sutherland-Hodgman against one plane), so that it projects without wrapping round."""
    out = []
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        a_in, b_in = a[2] >= near, b[2] >= near
        if a_in:
            out.append(a)
        if a_in != b_in:
            t = (near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out).reshape(-1, 3)


def strip_quads(strips: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """Quadrilaterals (Q x 4 x 3) between consecutive contact pairs of each axle whose four
    corners are all visible. ``strips`` is (A, M, 2, 3), ``visible`` (A, M, 2)."""
    quads = []
    for points, seen in zip(strips, visible, strict=True):
        corners = np.stack(
            [points[:-1, LEFT], points[:-1, RIGHT], points[1:, RIGHT], points[1:, LEFT]], axis=1
        )
        keep = seen[:-1].all(axis=1) & seen[1:].all(axis=1)
        quads.append(corners[keep])
    return np.concatenate(quads).reshape(-1, 4, 3)


def _pixels(polygons: np.ndarray, calibration: Calibration) -> np.ndarray:
    """Integer pixel corners (P x K x 2) of camera-frame polygons (P x K x 3), all in front."""
    pix = polygons @ calibration.K.T
    return np.round(pix[..., :2] / pix[..., 2:3]).astype(np.int32)


def draw_strips(
    mask: np.ndarray, calibration: Calibration, quads: np.ndarray, near: float
) -> int:
    """Mark the pixels of the LiDAR-frame quads (Q x 4 x 3) positive inside the valid
    (non-ignore) area of ``mask``, in place; returns the number of positive pixels."""
    cam = calibration.to_camera(quads.reshape(-1, 3)).reshape(-1, 4, 3)
    depth_ok = cam[:, :, 2] >= near
    front = depth_ok.all(axis=1)
    corners = _pixels(cam[front], calibration)
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    seen = (hi[:, 0] >= 0) & (lo[:, 0] < calibration.width)
    seen &= (hi[:, 1] >= 0) & (lo[:, 1] < calibration.height)
    polygons = list(corners[seen])
    for quad in cam[depth_ok.any(axis=1) & ~front]:
        polygons.append(_pixels(clip_near(quad, near)[None], calibration)[0])
    layer = np.zeros_like(mask)
    for polygon in polygons:
        cv2.fillPoly(layer, [polygon], POSITIVE)
    drawn = (layer == POSITIVE) & (mask != IGNORE)
    mask[drawn] = POSITIVE
    return int(np.count_nonzero(drawn))
