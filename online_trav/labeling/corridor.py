"""Corridor labels: fallback self-supervision for sources with no LiDAR and no poses.

Without a trajectory there is no ground the vehicle is known to have driven over, so we
assume the one thing a driving camera almost always sees: a flat strip of ground straight
ahead, as wide as the vehicle, from ``near`` to ``look_ahead`` metres. It is projected with
the frame's calibration, or an assumed pinhole (focal length and horizon row as fractions
of the image) when there is none, with the assumed camera height and pitch. The strip is
positive, everything else unlabeled; ground-truth masks are never used.
"""

from __future__ import annotations

import cv2
import numpy as np

from online_trav.config import CorridorConfig
from online_trav.frames import Calibration, Frame, LabeledFrame


def assumed_intrinsics(height: int, width: int, cfg: CorridorConfig) -> np.ndarray:
    """Pinhole K from the configured focal fraction and horizon row."""
    f = cfg.focal_fraction * width
    return np.array([[f, 0, width / 2], [0, f, cfg.horizon_fraction * height], [0, 0, 1]])


def corridor_polygon(K: np.ndarray, cfg: CorridorConfig) -> np.ndarray:
    """Image corners (4 x 2) of the ground strip, in a camera pitched down by ``pitch_deg``
    (camera axes: x right, y down, z forward)."""
    half = cfg.width / 2
    ground = np.array(
        [[-half, cfg.near], [half, cfg.near], [half, cfg.look_ahead], [-half, cfg.look_ahead]]
    )
    # level camera: ground points at height camera_height below the optical centre
    level = np.column_stack([ground[:, 0], np.full(4, cfg.camera_height), ground[:, 1]])
    pitch = np.deg2rad(cfg.pitch_deg)
    c, s = np.cos(pitch), np.sin(pitch)
    to_camera = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])  # tilt the view down
    cam = level @ to_camera.T
    if (cam[:, 2] <= 0).any():
        raise ValueError(f"corridor {cfg} lies behind the camera; check pitch_deg and near")
    pix = cam @ K.T
    return pix[:, :2] / pix[:, 2:3]


def corridor_mask(height: int, width: int, cfg: CorridorConfig, K: np.ndarray) -> np.ndarray:
    """H x W PU mask: 1 inside the projected corridor, 0 elsewhere."""
    mask = np.zeros((height, width), dtype=np.uint8)
    poly = np.round(corridor_polygon(K, cfg)).astype(np.int32)
    cv2.fillPoly(mask, [poly], 1)
    return mask


def label_frame(frame: Frame, cfg: CorridorConfig) -> LabeledFrame:
    """The frame with its corridor label (calibration K when present, else assumed)."""
    if frame.image is None:
        raise ValueError(f"frame {frame.index}: corridor labels need the image")
    h, w = frame.image.shape[:2]
    calib: Calibration | None = frame.calibration
    K = calib.K if calib is not None else assumed_intrinsics(h, w, cfg)
    mask = corridor_mask(h, w, cfg, K)
    return LabeledFrame(frame, mask, info={"labeler": "corridor", "calibrated": calib is not None})
