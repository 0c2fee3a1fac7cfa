"""The live ROS 2 node (`online-trav ros2`)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from online_trav.config.base import Section
from online_trav.ros2 import names


class Ros2Config(Section):
    """The live ROS 2 node (``online-trav ros2``): rmw_zenoh's wire format over Zenoh. The
    camera matrix, extrinsic and pairing tolerance come from ``sources.rosbag``."""

    distro: Literal["humble", "jazzy", "kilted", "rolling"] = Field(
        "jazzy",
        description="ROS 2 distribution of the system: its message definitions and type"
        " hashes (Jazzy, Kilted and Rolling share them; Humble has none)",
    )
    domain_id: int | None = Field(
        None, ge=0, le=names.MAX_DOMAIN_ID,
        description="ROS domain id (None: $ROS_DOMAIN_ID, else 0)",
    )
    connect: list[str] = Field(
        ["tcp/localhost:7447"], description="Zenoh endpoints to connect to: the rmw_zenoh router"
    )
    listen: list[str] = Field(
        ["tcp/localhost:0"], description="Zenoh endpoints to listen on, for peers on this host"
    )
    node_name: str = Field("online_trav", description="the node's name in the ROS graph")
    namespace: str = Field("/", description="the node's namespace")
    score_topic: str = Field("~/score", description="score image (32FC1, 0 to 1)")
    mask_topic: str = Field(
        "~/mask", description="thresholded score (mono8, 255 at or above viz.score_threshold)"
    )
    status_topic: str = Field("~/status", description="per-frame status, JSON in std_msgs/String")
    tf_static_topic: str = Field("/tf_static", description="static transforms (the extrinsic)")
    odom_topic: str = Field(
        "~/odom", description="the LiDAR odometry (nav_msgs/Odometry) of every posed frame"
    )
    tf_topic: str = Field("/tf", description="odometry as a transform, odom_frame -> the LiDAR's")
    grid_topic: str = Field(
        "~/grid",
        description="the traversability grid (nav_msgs/OccupancyGrid in odom_frame, cost 100 x"
        " (1 - score), -1 unknown) after every frame that updates it (mapping.enabled)",
    )
    odom_frame: str = Field("odom", description="frame id of the odometry and the grid")
    odom_child_frame: str | None = Field(
        None,
        description="child frame of the odometry (None: the scans' frame id; set it where the"
        " vehicle's own tf tree already gives the LiDAR a parent)",
    )
    image_transport: Literal["auto", "raw", "compressed"] = Field(
        "auto",
        description="type the image subscription announces (auto: compressed when the topic"
        " ends in /compressed); either type is decoded",
    )
    sensor_qos: Literal["sensor_data", "reliable"] = Field(
        "sensor_data",
        description="QoS of the inputs and outputs: sensor_data (best effort, depth 5, as"
        " camera and LiDAR drivers publish) or reliable (depth 10)",
    )
    pair_wait_s: float = Field(
        0.3, gt=0, description="longest an image waits for its scan before it goes without"
    )
    inbox: int = Field(
        64, gt=0, description="received messages held for the node; beyond, the oldest drop"
    )

    @field_validator("connect", "listen")
    @classmethod
    def _endpoints(cls, value: list[str], info) -> list[str]:
        return [names.check_endpoint(e, "", info.field_name == "listen") for e in value]

    @field_validator(
        "score_topic", "mask_topic", "status_topic", "tf_static_topic", "odom_topic", "tf_topic",
        "grid_topic",
    )
    @classmethod
    def _topic(cls, value: str) -> str:
        return names.check_topic(value, "")

    @field_validator("node_name")
    @classmethod
    def _node_name(cls, value: str) -> str:
        return names.check_node_name(value, "")

    @field_validator("namespace")
    @classmethod
    def _namespace(cls, value: str) -> str:
        return names.check_namespace(value, "")
