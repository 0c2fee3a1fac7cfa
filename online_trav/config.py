"""Validated configuration: YAML presets plus ``--set dotted.key=value`` overrides.

Every tunable number lives here (DESIGN.md), with the paper's value where it gives one.
The defaults of these models are the CPU preset; ``configs/default.yaml`` spells them out
and a test keeps the two equal.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError


class Section(BaseModel):
    """Base of every config section: unknown keys are errors, never silently ignored."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)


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


class OdometryConfig(Section):
    """KISS-ICP settings (names as in kiss_icp's own config) and our plausibility check."""

    voxel_size: float | None = Field(
        None, description="map voxel size in metres (None: max_range / 100, KISS-ICP's rule)"
    )
    max_range: float = Field(100.0, gt=0)
    min_range: float = Field(0.0, ge=0)
    max_points_per_voxel: int = Field(20, gt=0)
    deskew: bool = Field(True, description="deskew scans that carry per-point times")
    max_speed_mps: float = Field(
        40.0, gt=0, description="a step faster than this is reported as an implausible jump"
    )
    max_turn_rate_dps: float = Field(
        180.0, gt=0, description="a turn faster than this (deg/s) is reported as a jump"
    )


class VehicleConfig(Section):
    """Wheel geometry relative to the LiDAR (x forward, y left, z up), shared by the synthetic
    vehicle and the labeler so that labels match what the world renders."""

    track_width: float = Field(1.6, gt=0, description="distance between left and right wheels (m)")
    front_axle_x: float = Field(1.2, description="front axle position along x from the LiDAR (m)")
    rear_axle_x: float = Field(-1.5, description="rear axle position along x from the LiDAR (m)")
    ground_z: float = Field(-1.73, lt=0, description="wheel-ground contact height below LiDAR (m)")


class VizConfig(Section):
    max_points: int = Field(60000, gt=0, description="scan points logged per frame (subsampled)")
    image_scale: float = Field(1.0, gt=0, le=1.0, description="downscale of logged images")


class Config(Section):
    sources: SourcesConfig = SourcesConfig()
    odometry: OdometryConfig = OdometryConfig()
    vehicle: VehicleConfig = VehicleConfig()
    viz: VizConfig = VizConfig()


class ConfigError(ValueError):
    """A configuration file or override is invalid; the message names the key."""


def _format_validation(err: ValidationError, origin: str) -> str:
    lines = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"])
        msg = "unknown key" if e["type"] == "extra_forbidden" else e["msg"]
        lines.append(f"{key}: {msg}")
    return f"invalid configuration ({origin}): " + "; ".join(lines)


def apply_override(data: dict[str, Any], assignment: str) -> None:
    """Apply one ``dotted.key=value`` to a nested dict; the value is parsed as YAML."""
    if "=" not in assignment:
        raise ConfigError(f"override {assignment!r} is not of the form dotted.key=value")
    key, raw = assignment.split("=", 1)
    parts = [p for p in key.strip().split(".") if p]
    if not parts:
        raise ConfigError(f"override {assignment!r} has an empty key")
    node = data
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"override {key}: {part} is not a section")
        node = child
    node[parts[-1]] = yaml.safe_load(raw) if raw.strip() else None


def load_config(path: str | Path | None = None, overrides: list[str] | tuple = ()) -> Config:
    """Load a preset (or the built-in defaults), apply overrides, validate."""
    data: dict[str, Any] = {}
    origin = "built-in defaults"
    if path is not None:
        path = Path(path)
        origin = str(path)
        if not path.is_file():
            raise ConfigError(f"config file {path} does not exist")
        try:
            loaded = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise ConfigError(f"config file {path} is not valid YAML: {exc}") from exc
        if not isinstance(loaded, dict):
            raise ConfigError(f"config file {path} must hold a mapping at the top level")
        data = loaded
    for assignment in overrides:
        apply_override(data, assignment)
    if overrides:
        origin += " with --set " + ", ".join(overrides)
    try:
        return Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_validation(exc, origin)) from None
