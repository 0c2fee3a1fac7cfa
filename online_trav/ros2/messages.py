"""The node's outgoing messages: the score as a 32FC1 image, the thresholded mask as mono8
(255 traversable), both under the camera image's header; the status as JSON in a
``std_msgs/String``; the odometry (``nav_msgs/Odometry`` and the same pose as a /tf
transform) and the traversability grid as a ``nav_msgs/OccupancyGrid``, the map a costmap
layer reads (cost 100 x (1 - score), -1 unknown)."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from online_trav.ros2.interfaces import IMAGE, OCCUPANCY_GRID, ODOMETRY, STRING, Interfaces

UNKNOWN = -1
"""OccupancyGrid's value of a cell never seen."""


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


def quaternion(R: np.ndarray) -> dict[str, float]:
    """The unit quaternion of a proper rotation matrix."""
    w = np.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = np.sqrt(max(0.0, 1 + R[0, 0] - R[1, 1] - R[2, 2])) / 2
    y = np.sqrt(max(0.0, 1 - R[0, 0] + R[1, 1] - R[2, 2])) / 2
    z = np.sqrt(max(0.0, 1 - R[0, 0] - R[1, 1] + R[2, 2])) / 2
    x = np.copysign(x, R[2, 1] - R[1, 2])
    y = np.copysign(y, R[0, 2] - R[2, 0])
    z = np.copysign(z, R[1, 0] - R[0, 1])
    return {"w": float(w), "x": float(x), "y": float(y), "z": float(z)}


def _point_and_rotation(interfaces: Interfaces, T: np.ndarray, point_type: str) -> tuple:
    """The translation of ``T`` as a ``point_type`` (Point or Vector3) and its rotation."""
    x, y, z = (float(v) for v in T[:3, 3])
    rotation = interfaces.new("geometry_msgs/msg/Quaternion", **quaternion(T[:3, :3]))
    return interfaces.new(point_type, x=x, y=y, z=z), rotation


def transform_stamped(interfaces: Interfaces, header: Any, child_frame_id: str, T: np.ndarray):
    """``T`` (4 x 4, the child's pose in the header's frame) as a TransformStamped."""
    translation, rotation = _point_and_rotation(interfaces, T, "geometry_msgs/msg/Vector3")
    transform = interfaces.new(
        "geometry_msgs/msg/Transform", translation=translation, rotation=rotation
    )
    return interfaces.new(
        "geometry_msgs/msg/TransformStamped",
        header=header,
        child_frame_id=child_frame_id,
        transform=transform,
    )


def tf_message(interfaces: Interfaces, header: Any, child_frame_id: str, T: np.ndarray) -> Any:
    """One transform on /tf."""
    transform = transform_stamped(interfaces, header, child_frame_id, T)
    return interfaces.new("tf2_msgs/msg/TFMessage", transforms=[transform])


def _pose(interfaces: Interfaces, T: np.ndarray) -> Any:
    position, orientation = _point_and_rotation(interfaces, T, "geometry_msgs/msg/Point")
    return interfaces.new("geometry_msgs/msg/Pose", position=position, orientation=orientation)


def odometry(interfaces: Interfaces, header: Any, child_frame_id: str, T: np.ndarray) -> Any:
    """The pose ``T`` with unknown covariance (all zero, as many drivers publish) and no
    twist: LiDAR odometry gives positions, not velocities."""
    new = interfaces.new
    still = new("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.0)
    twist = new("geometry_msgs/msg/Twist", linear=still, angular=still)
    return new(
        ODOMETRY,
        header=header,
        child_frame_id=child_frame_id,
        pose=new("geometry_msgs/msg/PoseWithCovariance", pose=_pose(interfaces, T),
                 covariance=np.zeros(36)),
        twist=new("geometry_msgs/msg/TwistWithCovariance", twist=twist, covariance=np.zeros(36)),
    )


def grid_costs(window: np.ndarray) -> np.ndarray:
    """OccupancyGrid data of a grid window (n x n fused scores, axis 0 along x, axis 1
    along y, NaN unknown): row-major with rows along y, cost 100 x (1 - score)."""
    rows = window.T  # OccupancyGrid: index = y * width + x
    cost = np.rint(100.0 * (1.0 - np.clip(np.nan_to_num(rows, nan=0.0), 0.0, 1.0)))
    return np.where(np.isnan(rows), UNKNOWN, cost).astype(np.int8).ravel()


def occupancy_grid(
    interfaces: Interfaces, header: Any, window: np.ndarray, origin_xy: np.ndarray, cell_m: float
) -> Any:
    """The grid window as an OccupancyGrid whose cell (0, 0) lies at ``origin_xy`` of the
    header's frame (the odometry frame)."""
    new = interfaces.new
    n_x, n_y = window.shape
    corner = np.eye(4)
    corner[:2, 3] = origin_xy
    info = new(
        "nav_msgs/msg/MapMetaData",
        map_load_time=header.stamp,
        resolution=float(cell_m),
        width=n_x,
        height=n_y,
        origin=_pose(interfaces, corner),
    )
    return new(OCCUPANCY_GRID, header=header, info=info, data=grid_costs(window))
