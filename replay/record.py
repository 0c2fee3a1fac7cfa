"""A stored frame and its encoding as PNG blobs and metadata columns; derived arrays."""

from __future__ import annotations

import io
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class ReplayItem:
    """One labeled frame: image (H x W x 3 uint8 RGB), mask (H x W uint8) and metadata.
    ``provisional``: the label came from a shorter future than the full one, which is to
    replace it (``ReplayMemory.insert``)."""

    image: np.ndarray
    mask: np.ndarray
    time: float = 0.0
    pose: np.ndarray | None = None
    sequence: str = ""
    condition: str | None = None
    frame_index: int = -1
    id: int | None = None
    derived: Derived | None = None
    provisional: bool = False


@dataclass
class Derived:
    """Arrays computed from a stored frame by some versioned process (for online learning:
    encoder features and per-cell labels, tagged with the encoder version that made them).
    The memory stores them beside the frame and drops them with it; it does not interpret
    them."""

    arrays: dict[str, np.ndarray]
    version: int
    frame_id: int | None = None


def encode_arrays(arrays: dict[str, np.ndarray]) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def decode_arrays(blob: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(blob), allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def encode_png(array: np.ndarray, what: str) -> bytes:
    if array.ndim == 3:
        array = cv2.cvtColor(array, cv2.COLOR_RGB2BGR)
    ok, buffer = cv2.imencode(".png", array)
    if not ok:
        raise ValueError(f"could not encode the {what} ({array.shape}, {array.dtype}) as PNG")
    return buffer.tobytes()


def decode_png(blob: bytes, color: bool) -> np.ndarray:
    flag = cv2.IMREAD_COLOR if color else cv2.IMREAD_UNCHANGED
    array = cv2.imdecode(np.frombuffer(blob, np.uint8), flag)
    if array is None:
        raise ValueError("replay memory holds an undecodable PNG blob")
    return cv2.cvtColor(array, cv2.COLOR_BGR2RGB) if color else array


def encode_pose(pose: np.ndarray | None) -> bytes | None:
    return None if pose is None else np.asarray(pose, dtype=np.float64).reshape(16).tobytes()


def decode_pose(blob: bytes | None) -> np.ndarray | None:
    return None if blob is None else np.frombuffer(blob, np.float64).reshape(4, 4).copy()
