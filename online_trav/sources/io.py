"""File readers shared by the sources; each failure names the file and what is wrong."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from online_trav.sources.base import FrameError


def _decoded(path: Path, flags: int, what: str, unreadable: str) -> np.ndarray:
    """The image file decoded by OpenCV; errors say whether it is missing or unreadable."""
    if not path.is_file():
        raise FrameError(f"{path}: {what} file is missing")
    decoded = cv2.imread(str(path), flags)
    if decoded is None:
        raise FrameError(f"{path}: {unreadable}")
    return decoded


def read_image(path: Path) -> np.ndarray:
    """An image file as H x W x 3 uint8 RGB."""
    image = _decoded(
        path, cv2.IMREAD_COLOR, "image", "not a readable image (corrupt or unsupported format)"
    )
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def image_layout(path: Path) -> tuple[int, int, int]:
    """(height, width, channels) of an image file, from its header alone: what ``read_image``
    hides, since it makes every image three-channel."""
    try:
        with Image.open(path) as image:
            return image.height, image.width, len(image.getbands())
    except OSError as exc:  # PIL's UnidentifiedImageError too
        raise FrameError(f"{path}: not a readable image ({exc})") from None


def describe_layout(layout: tuple[int, int, int]) -> str:
    """``1242x375, 3 channels``."""
    height, width, channels = layout
    return f"{width}x{height}, {channels} channel{'s' if channels != 1 else ''}"


def read_mask(path: Path) -> np.ndarray:
    """A single-channel uint8 label image."""
    mask = _decoded(path, cv2.IMREAD_UNCHANGED, "mask", "not a readable mask image")
    if mask.ndim != 2:
        raise FrameError(f"{path}: mask must have one channel, found shape {mask.shape}")
    return mask.astype(np.uint8)


def read_scan_bin(path: Path, columns: int = 4) -> np.ndarray:
    """A float32 ``.bin`` scan (KITTI / RELLIS layout) as N x 4 (x, y, z, intensity)."""
    if not path.is_file():
        raise FrameError(f"{path}: scan file is missing")
    point_bytes = columns * np.dtype(np.float32).itemsize
    size = path.stat().st_size
    if size % point_bytes:  # reading floats alone would drop a cut point's last 1-3 bytes
        raise FrameError(
            f"{path}: {size} bytes is not a whole number of {columns}-float"
            f" ({point_bytes}-byte) points (truncated file?)"
        )
    return np.fromfile(path, dtype=np.float32).reshape(-1, columns)[:, :4]


def valid_rows(scan: np.ndarray) -> np.ndarray:
    """Which points are returns: finite and not at the origin (where LiDAR drivers put a
    missing return). A row's sum is finite only if all its values are, and its squared
    range is positive only off the origin; both are matrix-vector products, far cheaper
    than per-element tests and reductions over the N x 4 array (19 ms to 2 ms for a
    114k-point KITTI scan, with the test no longer made twice)."""
    with np.errstate(invalid="ignore", over="ignore"):  # NaN and inf rows are the point
        total = scan @ np.ones(scan.shape[1], dtype=scan.dtype)
        squared = np.square(scan[:, :3]) @ np.ones(3, dtype=scan.dtype)
    return np.isfinite(total) & np.isfinite(squared) & (squared > 0)


def valid_points(scan: np.ndarray, origin: str) -> np.ndarray:
    """The scan's ``valid_rows``; a scan with none left is a bad frame."""
    keep = valid_rows(scan)
    if not keep.any():
        finite = int(np.isfinite(scan).all(axis=1).sum())
        raise FrameError(
            f"{origin}: scan has no valid points ({len(scan) - finite} NaN/inf rows,"
            f" {finite} at the origin, of {len(scan)})"
        )
    return np.ascontiguousarray(scan[keep], dtype=np.float32)
