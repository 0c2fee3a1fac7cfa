"""Score maps, masks and titles as RGB tiles: what the report's grids and
``tools/score_maps.py`` put side by side, so that a map that looks the same on every frame
(a position prior, whatever its AUROC) is seen."""

from __future__ import annotations

import cv2
import numpy as np


def score_image(score: np.ndarray) -> np.ndarray:
    """A score map in [0, 1] as an RGB image (turbo colour map: blue 0, red 1)."""
    gray = np.clip(score * 255, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(cv2.applyColorMap(gray, cv2.COLORMAP_TURBO)[..., ::-1])


def mask_image(mask: np.ndarray) -> np.ndarray:
    """1 white, 0 black, 255 (ignore) grey."""
    out = np.where(mask == 1, 255, 0).astype(np.uint8)
    out[mask == 255] = 128
    return np.repeat(out[..., None], 3, axis=2)


def titled(tile: np.ndarray, title: str) -> np.ndarray:
    """The tile with its title written in its top-left corner."""
    tile = np.ascontiguousarray(tile)
    scale = max(tile.shape[0] / 400, 0.3)
    for color, width in (((0, 0, 0), 3), ((255, 255, 255), 1)):
        cv2.putText(tile, title, (4, int(16 * scale) + 4), cv2.FONT_HERSHEY_SIMPLEX, scale,
                    color, width, cv2.LINE_AA)
    return tile
