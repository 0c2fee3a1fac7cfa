"""The node's outgoing messages: the score as a 32FC1 image, the thresholded mask as mono8
(255 traversable), both under the camera image's header, and the status as JSON in a
``std_msgs/String``."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from online_trav.ros2.interfaces import IMAGE, STRING, Interfaces


def _image(interfaces: Interfaces, header: Any, pixels: np.ndarray, encoding: str) -> Any:
    height, width = pixels.shape
    return interfaces.new(
        IMAGE,
        header=header,
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=0,
        step=width * pixels.dtype.itemsize,
        data=np.ascontiguousarray(pixels).view(np.uint8).ravel(),
    )


def score_image(interfaces: Interfaces, header: Any, score: np.ndarray) -> Any:
    """Traversability in [0, 1] per pixel, little-endian float32."""
    return _image(interfaces, header, score.astype("<f4"), "32FC1")


def mask_image(interfaces: Interfaces, header: Any, score: np.ndarray, threshold: float) -> Any:
    """255 where the score is at or above the threshold, else 0."""
    mask = np.where(score >= threshold, 255, 0).astype(np.uint8)
    return _image(interfaces, header, mask, "mono8")


def status_message(interfaces: Interfaces, status: dict) -> Any:
    return interfaces.new(STRING, data=json.dumps(status, separators=(",", ":")))
