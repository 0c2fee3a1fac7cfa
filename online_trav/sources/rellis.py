"""RELLIS-3D frames: Basler camera image, human label mask and Ouster OS1 scan.

A folder holds ``frameNNNNNN-SECONDS_MILLIS.jpg`` images with ``.png`` label masks of the
same stem, ``NNNNNN.bin`` scans (all-zero rows are no return), ``camera_info.txt``
(fx fy cx cy) and ``transforms.yaml`` (the Ouster-to-camera pose, inverted here).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import yaml

from online_trav.config import Config, RellisConfig
from online_trav.files import read_text
from online_trav.frames import Calibration, Frame
from online_trav.sources.base import FrameError, Selection, Source, SourceError, existing_dir
from online_trav.sources.io import read_image, read_mask, read_scan_bin, valid_points
from online_trav.sources.labels import traversability_mask

IMAGE_NAME = re.compile(r"frame(\d+)-(\d+)_(\d+)\.jpg$")
TRANSFORM_KEY = "os1_cloud_node-pylon_camera_node"


def quaternion_pose(q: dict, t: dict) -> np.ndarray:
    """4x4 pose from a ``{w, x, y, z}`` quaternion and ``{x, y, z}`` translation."""
    w, x, y, z = (float(q[k]) for k in ("w", "x", "y", "z"))
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = [float(t[k]) for k in ("x", "y", "z")]
    return T


def rellis_calibration(root: Path, image_size: tuple[int, int]) -> Calibration:
    info, transforms = root / "camera_info.txt", root / "transforms.yaml"
    for path in (info, transforms):
        if not path.is_file():
            raise SourceError(f"rellis:{root}: calibration file {path.name} is missing")
    try:
        fx, fy, cx, cy = (float(v) for v in read_text(info).split()[:4])
    except ValueError as exc:
        raise SourceError(f"{info}: expected four numbers fx fy cx cy") from exc
    pose = (yaml.safe_load(read_text(transforms)) or {}).get(TRANSFORM_KEY)
    if not pose or "q" not in pose or "t" not in pose:
        raise SourceError(f"{transforms}: no {TRANSFORM_KEY} entry with q and t")
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    try:
        T_cam_lidar = np.linalg.inv(quaternion_pose(pose["q"], pose["t"]))
        return Calibration(K=K, T_cam_lidar=T_cam_lidar, image_size=image_size)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise SourceError(f"{info}, {transforms} ({TRANSFORM_KEY}): {exc}") from None


class RellisSource(Source):
    has_lidar = True
    has_ground_truth = True

    def __init__(self, root: Path, settings: RellisConfig, selection: Selection) -> None:
        super().__init__(selection)
        self.root = root
        self.settings = settings
        self.rate_hz = settings.rate_hz
        matches = sorted(
            (m for p in root.glob("frame*.jpg") if (m := IMAGE_NAME.search(p.name))),
            key=lambda m: (int(m.group(2)), int(m.group(3))),
        )
        if not matches:
            raise SourceError(f"rellis:{root}: no frameNNNNNN-SECONDS_MILLIS.jpg images")
        self.entries = [
            (root / m.group(0), root / f"{m.group(1)}.bin", int(m.group(2)) + int(m.group(3)) / 1e3)
            for m in matches
        ]
        self.t0 = self.entries[0][2]
        self._calibration = rellis_calibration(root, read_image(self.entries[0][0]).shape[:2])

    def raw_length(self) -> int:
        return len(self.entries)

    def read(self, index: int) -> Frame:
        image_path, scan_path, stamp = self.entries[index]
        scan = valid_points(read_scan_bin(scan_path), str(scan_path))
        mask_path = image_path.with_suffix(".png")
        gt = None
        if mask_path.is_file():
            gt = traversability_mask(
                read_mask(mask_path),
                self.settings.traversable_classes,
                non_traversable=self.settings.non_traversable_classes,
            )
        image = read_image(image_path)
        if image.shape[:2] != self._calibration.image_size:
            raise FrameError(f"{image_path}: image size differs from the first frame's")
        return Frame(
            index=index,
            time=stamp - self.t0,
            image=image,
            scan=scan,
            calibration=self._calibration,
            gt_mask=gt,
            sequence=str(self.root),
        )


def open_rellis(target: str, params: dict, config: Config, selection: Selection) -> RellisSource:
    root = existing_dir("rellis", target)
    return RellisSource(root, config.sources.rellis, selection)
