"""Settings of the data sources: KITTI, image folders, RELLIS-3D and ROS bags."""

from __future__ import annotations

from pydantic import Field

from online_trav.config.base import Section


class KittiConfig(Section):
    rate_hz: float = Field(10.0, gt=0, description="frame rate assumed without timestamps.txt")


class FolderConfig(Section):
    rate_hz: float = Field(15.0, gt=0, description="frame rate of an image folder")
    image_dir: str = Field("val", description="sub-folder with the images ('' = the folder)")
    mask_dir: str = Field("valannot", description="sub-folder with class-id masks, if any")
    traversable_classes: list[int] = Field(
        [3], description="mask class ids that are traversable (CamVid: 3 Road)"
    )
    ignore_classes: list[int] = Field([11], description="mask class ids to ignore (CamVid: 11)")


class RellisConfig(Section):
    rate_hz: float = Field(10.0, gt=0)
    traversable_classes: list[int] = Field(
        [1, 3, 10, 23, 33], description="grass, dirt, asphalt, concrete, mud (paper's rule)"
    )
    non_traversable_classes: list[int] = Field(
        [4, 5, 8, 9, 17, 18, 19, 27, 34],
        description="tree, pole, vehicle, object, person, fence, bush, barrier, rubble",
    )


class RosbagConfig(Section):
    pair_tolerance_s: float = Field(
        0.05, gt=0, description="largest image-to-scan time gap when pairing messages"
    )
    camera_frame: str | None = Field(None, description="tf frame of the camera (default: image)")
    lidar_frame: str | None = Field(None, description="tf frame of the LiDAR (default: cloud)")
    T_cam_lidar: list[list[float]] | None = Field(
        None, description="4x4 extrinsic; overrides /tf_static when given"
    )
    K: list[list[float]] | None = Field(None, description="3x3 camera matrix without CameraInfo")


class SourcesConfig(Section):
    kitti: KittiConfig = KittiConfig()
    folder: FolderConfig = FolderConfig()
    rellis: RellisConfig = RellisConfig()
    rosbag: RosbagConfig = RosbagConfig()
