"""Frames as the messages a vehicle's drivers publish: camera image (rgb8), point cloud
(x, y, z, intensity, per-point time t), CameraInfo and the /tf_static transform from the
LiDAR to the camera. What the tests write into bags and play to the node, and what
``tools/bench_ros2.py`` plays to it live."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from online_trav.frames import Calibration, Frame
from online_trav.ros2.interfaces import (
    CAMERA_INFO,
    COMPRESSED_IMAGE,
    IMAGE,
    POINT_CLOUD,
    TF_MESSAGE,
    Interfaces,
)
from online_trav.ros2.messages import transform_stamped

CAMERA_FRAME, LIDAR_FRAME = "camera", "lidar"
_FIELDS = ("x", "y", "z", "intensity", "t")


def header(interfaces: Interfaces, stamp_ns: int, frame_id: str) -> Any:
    sec, nanosec = divmod(stamp_ns, 10**9)
    stamp = interfaces.new("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)
    return interfaces.new("std_msgs/msg/Header", stamp=stamp, frame_id=frame_id)


def calibration_messages(
    interfaces: Interfaces, calibration: Calibration, stamp_ns: int
) -> tuple[Any, Any]:
    """The /tf_static message (LiDAR parent, camera child) and the CameraInfo."""
    new = interfaces.new
    T_lidar_cam = np.linalg.inv(calibration.T_cam_lidar)
    transform = transform_stamped(
        interfaces, header(interfaces, stamp_ns, LIDAR_FRAME), CAMERA_FRAME, T_lidar_cam
    )
    K = calibration.K
    info = new(
        CAMERA_INFO,
        header=header(interfaces, stamp_ns, CAMERA_FRAME),
        height=calibration.height,
        width=calibration.width,
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=K.ravel(),
        r=np.eye(3).ravel(),
        p=np.hstack([K, np.zeros((3, 1))]).ravel(),
        binning_x=0,
        binning_y=0,
        roi=new(
            "sensor_msgs/msg/RegionOfInterest",
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False,
        ),
    )
    return new(TF_MESSAGE, transforms=[transform]), info


def frame_messages(
    interfaces: Interfaces, frame: Frame, stamp_ns: int, compressed: bool = False
) -> tuple[Any, Any]:
    """The frame's image (``compressed``: a lossless PNG CompressedImage) and point cloud,
    both stamped ``stamp_ns``."""
    new = interfaces.new
    height, width = frame.image.shape[:2]
    stamped = header(interfaces, stamp_ns, CAMERA_FRAME)
    if compressed:
        _, png = cv2.imencode(".png", cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR))
        image = new(COMPRESSED_IMAGE, header=stamped, format="png", data=png.ravel())
    else:
        image = new(
            IMAGE,
            header=stamped,
            height=height,
            width=width,
            encoding="rgb8",
            is_bigendian=0,
            step=3 * width,
            data=np.ascontiguousarray(frame.image).ravel(),
        )
    times = np.zeros(len(frame.scan)) if frame.point_times is None else frame.point_times
    points = np.hstack([frame.scan, times[:, None]]).astype(np.float32)
    fields = [
        new("sensor_msgs/msg/PointField", name=name, offset=4 * i, datatype=7, count=1)
        for i, name in enumerate(_FIELDS)
    ]
    cloud = new(
        POINT_CLOUD,
        header=header(interfaces, stamp_ns, LIDAR_FRAME),
        height=1,
        width=len(points),
        fields=fields,
        is_bigendian=False,
        point_step=4 * len(_FIELDS),
        row_step=4 * len(_FIELDS) * len(points),
        data=points.view(np.uint8).ravel(),
        is_dense=True,
    )
    return image, cloud
