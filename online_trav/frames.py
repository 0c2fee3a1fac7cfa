"""Value types that cross module boundaries.

Nothing downstream of a source depends on a dataset format: every reader turns its files
into these. Conventions (docs/design.md): poses are 4x4 float64 ``T_a_b`` mapping frame b into
frame a; images are H x W x 3 uint8 RGB; scans are N x 4 float32 (x, y, z, intensity) in the
LiDAR frame; masks use 1 / 0 / 255 codes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

IGNORE = 255
"""Mask code for pixels that carry no information (outside the valid area, unlabelled)."""

ROTATION_TOLERANCE = 1e-2
"""Largest deviation of ``R R^T`` from the identity accepted as a rotation (calibration files
round their matrices to a few digits)."""

PREFILTER_MARGIN_M = 0.01
"""``Calibration.project`` transforms exactly every point whose depth, taken in the points'
own precision, is above ``min_depth`` less this (float32 rounds a 100 m depth by under
1e-5 m), so the prefilter drops no point the exact test keeps."""


def check_intrinsics(K: np.ndarray, what: str = "K") -> None:
    """ValueError naming ``what`` when a camera matrix cannot project: a NaN or a zero focal
    length would otherwise pass silently and make every label empty."""
    K = np.asarray(K, dtype=np.float64)
    if not np.isfinite(K).all():
        raise ValueError(f"{what} has non-finite values (NaN or inf)")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(
            f"{what} has focal lengths fx {K[0, 0]:g}, fy {K[1, 1]:g}; both must be positive"
        )


def check_rotation(R: np.ndarray, what: str = "rotation") -> None:
    """ValueError naming ``what`` when a 3x3 matrix is not a proper rotation (non-finite,
    singular, scaled or mirrored), which would misplace every projected point."""
    R = np.asarray(R, dtype=np.float64)
    if not np.isfinite(R).all():
        raise ValueError(f"{what} has non-finite values (NaN or inf)")
    det = float(np.linalg.det(R))
    if det <= 0 or not np.allclose(R @ R.T, np.eye(3), atol=ROTATION_TOLERANCE):
        raise ValueError(f"{what} is not a rotation matrix (determinant {det:.3g})")


@dataclass(frozen=True)
class Calibration:
    """Pinhole camera and its extrinsic to the LiDAR.

    ``image_size`` is ``(height, width)``, the order of ``image.shape[:2]``.
    """

    K: np.ndarray
    T_cam_lidar: np.ndarray
    image_size: tuple[int, int]

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", np.asarray(self.K, dtype=np.float64).reshape(3, 3))
        T = np.asarray(self.T_cam_lidar, dtype=np.float64).reshape(4, 4)
        object.__setattr__(self, "T_cam_lidar", T)
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))
        self._validate()

    def _validate(self) -> None:
        """Refuse what cannot project, naming the field (callers add the file)."""
        check_intrinsics(self.K, "K")
        if not np.isfinite(self.T_cam_lidar).all():
            raise ValueError("T_cam_lidar has non-finite values (NaN or inf)")
        check_rotation(self.T_cam_lidar[:3, :3], "the rotation of T_cam_lidar")
        if min(self.image_size) <= 0:
            raise ValueError(f"image size {self.image_size} (height, width) must be positive")

    @property
    def height(self) -> int:
        return self.image_size[0]

    @property
    def width(self) -> int:
        return self.image_size[1]

    def to_camera(self, points_lidar: np.ndarray) -> np.ndarray:
        """Points (N x >=3, LiDAR frame) in the camera frame (N x 3)."""
        xyz = np.asarray(points_lidar, dtype=np.float64)[:, :3]
        return xyz @ self.T_cam_lidar[:3, :3].T + self.T_cam_lidar[:3, 3]

    def project(
        self, points_lidar: np.ndarray, min_depth: float = 0.1
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Project LiDAR points into the image.

        Returns pixel coordinates ``uv`` (M x 2, float), their camera depth (M,) and the
        indices (M,) of the input points that lie in front of the camera and inside the image.
        """
        points = np.asarray(points_lidar)[:, :3]
        if points.dtype.kind != "f":
            points = points.astype(np.float64)
        # depth alone first, in the points' own precision, with a margin for its rounding:
        # a 360-degree scan has most of its points behind the camera, and the float64
        # transform of all of them was most of the time (10 ms of a 114 000-point scan)
        row = self.T_cam_lidar[2]
        rough = points @ row[:3].astype(points.dtype) + points.dtype.type(row[3])
        near = np.flatnonzero(rough > min_depth - PREFILTER_MARGIN_M)
        cam = self.to_camera(points[near])
        in_front = cam[:, 2] > min_depth
        idx = near[in_front]
        cam = cam[in_front]
        pix = cam @ self.K.T
        uv = pix[:, :2] / pix[:, 2:3]
        inside = (
            (uv[:, 0] >= 0) & (uv[:, 0] < self.width) & (uv[:, 1] >= 0) & (uv[:, 1] < self.height)
        )
        return uv[inside], cam[inside, 2], idx[inside]

    def summary(self) -> dict:
        """Human- and JSON-friendly description of the calibration."""
        return {
            "image_size": [self.width, self.height],
            "fx": float(self.K[0, 0]),
            "fy": float(self.K[1, 1]),
            "cx": float(self.K[0, 2]),
            "cy": float(self.K[1, 2]),
            "T_cam_lidar": self.T_cam_lidar.round(6).tolist(),
        }


@dataclass
class Frame:
    """One synchronised sensor sample: a camera image and, where the vehicle has one, a scan.

    ``gt_mask`` (1 traversable, 0 not, 255 ignore) and ``gt_pose`` (``T_world_lidar``) are set
    only by sources that have ground truth. ``condition`` names the weather or lighting
    segment of schedules that change conditions, so metrics can be split by it.
    ``gt_hazards`` (same size as the image, uint16) marks the pixels of hazards on the
    vehicle's route with the hazard's number (0: none), where the source places them: the
    hazard figure of ``eval`` scores each hazard against the traversable ground around it.
    """

    index: int
    time: float
    image: np.ndarray | None
    scan: np.ndarray | None = None
    point_times: np.ndarray | None = None
    calibration: Calibration | None = None
    gt_mask: np.ndarray | None = None
    gt_pose: np.ndarray | None = None
    condition: str | None = None
    sequence: str = ""
    gt_hazards: np.ndarray | None = None

    @property
    def has_scan(self) -> bool:
        return self.scan is not None and len(self.scan) > 0


@dataclass
class LabeledFrame:
    """A frame with its self-supervised PU label (1 positive, 0 unlabeled, 255 ignore).

    ``pose`` is the ``T_world_lidar`` the labeler used; ``info`` carries per-frame counts
    (positive fraction, filtered and denoised points, the reason of an empty label).
    ``provisional``: made from the shorter ``labeling.provisional_horizon`` future; the
    full-horizon label of the same frame (final) follows.
    """

    frame: Frame
    pu_mask: np.ndarray
    pose: np.ndarray | None = None
    info: dict = field(default_factory=dict)
    provisional: bool = False
