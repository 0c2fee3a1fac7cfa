"""KITTI raw "sync" drives: ``image_02`` colour camera and Velodyne scans.

Optional extras in the drive folder, as ``tools/make_synthetic.py`` writes them, so that a
pre-rendered synthetic sequence streams from disk like a recorded drive, with prequential
figures: ``gt_mask/data/NAME.png`` (1 traversable, 0 not, 255 ignore),
``velodyne_points/times/NAME.npy`` (per-point times for deskewing), ``poses.txt`` (12
numbers of T_world_lidar per frame) and ``conditions.txt`` (one name per frame).

Calibration comes from ``calib_cam_to_cam.txt`` and ``calib_velo_to_cam.txt`` in the drive
folder or its parent date folder (where KITTI ships them). The camera matrix of
``image_02`` is ``P_rect_02[:, :3]``; its extrinsic composes the rectified-camera baseline
``K^-1 P_rect_02[:, 3]``, ``R_rect_00`` and velo-to-cam.
"""

from __future__ import annotations

import logging
from datetime import datetime
from pathlib import Path

import numpy as np

from online_trav.config import Config
from online_trav.files import read_text
from online_trav.frames import Calibration, Frame, check_intrinsics, check_rotation
from online_trav.sources.base import (
    FrameError,
    Selection,
    Source,
    SourceError,
    existing_dir,
    rate_param,
)
from online_trav.sources.io import (
    read_image,
    read_mask,
    read_scan_bin,
    valid_points,
    valid_rows,
)

log = logging.getLogger(__name__)

CAMERA = "image_02"
LIDAR = "velodyne_points"
MASKS = "gt_mask"


def read_calib_file(path: Path) -> dict[str, np.ndarray]:
    """``key: numbers`` lines of a KITTI calibration file; non-numeric values are skipped."""
    values: dict[str, np.ndarray] = {}
    for line in read_text(path).splitlines():
        key, sep, rest = line.partition(":")
        if not sep:
            continue
        try:
            values[key.strip()] = np.array([float(x) for x in rest.split()])
        except ValueError:
            continue
    return values


def _find_calib(drive: Path, name: str) -> Path:
    for folder in (drive, drive.parent):
        if (folder / name).is_file():
            return folder / name
    raise SourceError(f"kitti:{drive}: calibration file {name} not found in {drive} or its parent")


def _require(values: dict[str, np.ndarray], key: str, size: int, path: Path) -> np.ndarray:
    if key not in values or values[key].size != size:
        raise SourceError(f"{path}: missing or malformed {key} (expected {size} numbers)")
    if not np.isfinite(values[key]).all():
        raise SourceError(f"{path}: {key} has non-finite values (NaN or inf)")
    return values[key]


def _checked(check, matrix: np.ndarray, path: Path, key: str) -> np.ndarray:
    """``matrix`` once ``check`` accepts it; its ValueError becomes a SourceError naming the
    file and key."""
    try:
        check(matrix, f"{path}: {key}")
    except ValueError as exc:
        raise SourceError(str(exc)) from None
    return matrix


def kitti_calibration(drive: Path, image_size: tuple[int, int]) -> Calibration:
    """Camera matrix and LiDAR-to-camera extrinsic of ``image_02``."""
    cam_path = _find_calib(drive, "calib_cam_to_cam.txt")
    velo_path = _find_calib(drive, "calib_velo_to_cam.txt")
    cam = read_calib_file(cam_path)
    velo = read_calib_file(velo_path)
    P = _require(cam, "P_rect_02", 12, cam_path).reshape(3, 4)
    R_rect = np.eye(4)
    R_rect[:3, :3] = _checked(
        check_rotation, _require(cam, "R_rect_00", 9, cam_path).reshape(3, 3), cam_path, "R_rect_00"
    )
    T_cam0_velo = np.eye(4)
    T_cam0_velo[:3, :3] = _checked(
        check_rotation, _require(velo, "R", 9, velo_path).reshape(3, 3), velo_path, "R"
    )
    T_cam0_velo[:3, 3] = _require(velo, "T", 3, velo_path)
    K = _checked(check_intrinsics, P[:, :3], cam_path, "P_rect_02")
    T_cam2_rect0 = np.eye(4)
    T_cam2_rect0[:3, 3] = np.linalg.solve(K, P[:, 3])
    return Calibration(K=K, T_cam_lidar=T_cam2_rect0 @ R_rect @ T_cam0_velo, image_size=image_size)


def read_timestamps(path: Path) -> np.ndarray:
    """Seconds since the first line of a KITTI ``timestamps.txt`` (nanosecond strings)."""
    times = []
    for n, line in enumerate(read_text(path).split("\n"), start=1):
        line = line.strip()
        if not line:
            continue
        date, _, frac = line.partition(".")
        try:
            stamp = datetime.strptime(date, "%Y-%m-%d %H:%M:%S").timestamp()
            times.append(stamp + (float("0." + frac) if frac else 0.0))
        except ValueError as exc:
            raise SourceError(f"{path}:{n}: unreadable timestamp {line!r}") from exc
    stamps = np.array(times)
    return stamps - stamps[0] if len(stamps) else stamps


class KittiSource(Source):
    has_lidar = True

    def __init__(self, drive: Path, rate_hz: float, selection: Selection) -> None:
        super().__init__(selection)
        self.drive = drive
        image_dir = drive / CAMERA / "data"
        if not image_dir.is_dir():
            raise SourceError(f"kitti:{drive}: no {CAMERA}/data folder (not a KITTI raw drive?)")
        self.images = sorted(image_dir.glob("*.png"))
        if not self.images:
            raise SourceError(f"kitti:{drive}: {image_dir} holds no PNG images")
        self.scan_dir = drive / LIDAR / "data"
        self.has_lidar = self.scan_dir.is_dir()
        if not self.has_lidar:
            log.warning(
                "kitti:%s has no %s/data folder: image-only, so labels come from the fixed"
                " driving corridor (corridor.*), not from the vehicle's trajectory",
                drive,
                LIDAR,
            )
        self.rate_hz = rate_hz
        self._calibration = kitti_calibration(drive, self._image_size())
        self.times = self._frame_times(drive / CAMERA / "timestamps.txt", rate_hz)
        self.mask_dir = drive / MASKS / "data"
        self.has_ground_truth = self.mask_dir.is_dir()
        self.point_time_dir = drive / LIDAR / "times"
        self.poses = self._per_frame_lines(drive / "poses.txt")
        self.has_poses = self.poses is not None
        self.conditions = self._per_frame_lines(drive / "conditions.txt")

    def _image_size(self) -> tuple[int, int]:
        """(height, width) of the first readable image: a corrupt one is a frame to skip,
        like any other bad frame, not a reason to refuse the drive."""
        for path in self.images:
            try:
                return read_image(path).shape[:2]
            except FrameError as exc:
                log.warning("%s; taking the image size from a later image", exc)
        raise SourceError(f"kitti:{self.drive}: none of its {len(self.images)} images is readable")

    def _frame_times(self, path: Path, rate_hz: float) -> np.ndarray:
        if path.is_file():
            times = read_timestamps(path)
            if len(times) >= len(self.images):
                if len(times) > 1:
                    self.rate_hz = float((len(times) - 1) / max(times[-1] - times[0], 1e-9))
                return times
            log.warning(
                "%s has %d lines for %d images; using %.1f Hz",
                path,
                len(times),
                len(self.images),
                rate_hz,
            )
        else:
            log.warning("kitti:%s has no %s; assuming %.1f Hz", self.drive, path.name, rate_hz)
        return np.arange(len(self.images)) / rate_hz

    def _per_frame_lines(self, path: Path) -> list[str] | None:
        """The lines of an optional per-frame file; one per image, or it is an error."""
        if not path.is_file():
            return None
        lines = [line.strip() for line in read_text(path).splitlines() if line.strip()]
        if len(lines) != len(self.images):
            raise SourceError(f"{path}: {len(lines)} lines for {len(self.images)} images")
        return lines

    def _pose(self, index: int) -> np.ndarray | None:
        if self.poses is None:
            return None
        try:
            top = np.array(self.poses[index].split(), dtype=np.float64).reshape(3, 4)
        except ValueError:
            where = f"{self.drive / 'poses.txt'}:{index + 1}"
            raise FrameError(f"{where}: expected 12 numbers") from None
        return np.concatenate([top, [[0.0, 0.0, 0.0, 1.0]]])

    def _point_times(self, stem: str, raw: np.ndarray) -> np.ndarray | None:
        """Per-point times of the scan's valid rows, where the drive has them."""
        path = self.point_time_dir / f"{stem}.npy"
        if not path.is_file():
            return None
        try:
            times = np.load(path, allow_pickle=False).astype(np.float64).ravel()
        except (OSError, ValueError) as exc:
            raise FrameError(f"{path}: unreadable point times ({exc})") from None
        if len(times) != len(raw):
            raise FrameError(f"{path}: {len(times)} point times for {len(raw)} points")
        return times[valid_rows(raw)]

    def raw_length(self) -> int:
        return len(self.images)

    def read(self, index: int) -> Frame:
        image_path = self.images[index]
        image = read_image(image_path)
        if image.shape[:2] != self._calibration.image_size:
            raise FrameError(
                f"{image_path}: image is {image.shape[1]}x{image.shape[0]}, the drive's first "
                f"readable image is {self._calibration.width}x{self._calibration.height}"
            )
        scan = point_times = gt_mask = None
        if self.has_lidar:
            scan_path = self.scan_dir / (image_path.stem + ".bin")
            raw = read_scan_bin(scan_path)
            scan = valid_points(raw, str(scan_path))
            point_times = self._point_times(image_path.stem, raw)
        if self.has_ground_truth:
            gt_mask = read_mask(self.mask_dir / image_path.name)
            if gt_mask.shape != image.shape[:2]:
                raise FrameError(f"{self.mask_dir / image_path.name}: mask and image sizes differ")
        return Frame(
            index=index,
            time=float(self.times[index]),
            image=image,
            scan=scan,
            point_times=point_times,
            calibration=self._calibration,
            gt_mask=gt_mask,
            gt_pose=self._pose(index),
            condition=None if self.conditions is None else self.conditions[index],
            sequence=str(self.drive),
        )


def open_kitti(target: str, params: dict, config: Config, selection: Selection) -> KittiSource:
    drive = existing_dir("kitti", target)
    rate = rate_param("kitti", target, params, config.sources.kitti.rate_hz)
    return KittiSource(drive, rate, selection)
