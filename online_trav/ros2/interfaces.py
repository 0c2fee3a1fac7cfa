"""The message types the node speaks, their type hashes per ROS 2 distribution, and their
CDR encoding (``rosbags``' serialisers: the bytes rmw_zenoh puts on the wire, little-endian
CDR behind a 4-byte encapsulation header, as rosbag2 also records them)."""

from __future__ import annotations

from typing import Any, Literal

from rosbags.typesys import Stores, get_typestore

from online_trav.ros2.wire import dds_type_name

Distro = Literal["humble", "jazzy", "kilted", "rolling"]

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
POINT_CLOUD = "sensor_msgs/msg/PointCloud2"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
STRING = "std_msgs/msg/String"
ODOMETRY = "nav_msgs/msg/Odometry"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"

NO_TYPE_HASH = "TypeHashNotSupported"
"""What rmw_zenoh writes for the type hash on Humble, which has none (REP-2016 came with
Iron)."""

_STORES = {
    "humble": Stores.ROS2_HUMBLE,
    "jazzy": Stores.ROS2_JAZZY,
    "kilted": Stores.ROS2_KILTED,
    "rolling": Stores.LATEST,
}


class Interfaces:
    """Message classes, type names and hashes, and CDR for one distribution."""

    def __init__(self, distro: Distro) -> None:
        self.distro = distro
        self.store = get_typestore(_STORES[distro])

    def type_hash(self, ros_type: str) -> str:
        """``RIHS01_<sha256>`` (REP-2016) from Iron on, the placeholder on Humble."""
        if self.distro == "humble":
            return NO_TYPE_HASH
        return self.store.hash_rihs01(ros_type)

    def dds_name(self, ros_type: str) -> str:
        return dds_type_name(ros_type)

    def new(self, ros_type: str, **fields: Any) -> Any:
        """A message of ``ros_type`` with these fields."""
        return self.store.types[ros_type](**fields)

    def serialize(self, message: Any, ros_type: str) -> bytes:
        return bytes(self.store.serialize_cdr(message, ros_type))

    def deserialize(self, data: bytes, ros_type: str) -> Any:
        return self.store.deserialize_cdr(data, ros_type)
