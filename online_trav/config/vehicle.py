"""The vehicle: KISS-ICP odometry and the wheel geometry the labels are drawn with."""

from __future__ import annotations

from pydantic import Field

from online_trav.config.base import Section


class OdometryConfig(Section):
    """KISS-ICP settings (names as in kiss_icp's own config) and our plausibility check."""

    voxel_size: float | None = Field(
        None, description="map voxel size in metres (None: max_range / 100, KISS-ICP's rule)"
    )
    max_range: float = Field(100.0, gt=0)
    min_range: float = Field(0.0, ge=0)
    max_points_per_voxel: int = Field(20, gt=0)
    convergence_criterion: float = Field(
        5e-3,
        gt=0,
        description="ICP stops when a step's pose update is smaller than this (KISS-ICP: 1e-4)",
    )
    max_num_threads: int = Field(
        1,
        ge=0,
        description="threads of KISS-ICP's registration (0: every core); one costs less CPU"
        " a scan (13 to 16 ms against 16 to 20 with two, 28 k returns on 2 cores), which"
        " the trainer gets",
    )
    deskew: bool = Field(True, description="deskew scans that carry per-point times")
    scan_stride: int = Field(
        1,
        ge=1,
        description="register every Nth scan; the poses between carry on at the last"
        " registered motion (KISS-ICP's own prediction); 2 took two thirds of the CPU, a"
        " registration over two scans' motion costing more (docs/settings.md)",
    )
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
    height_m: float = Field(
        2.0,
        gt=0,
        description="height of the vehicle above the wheels' ground (m): what hangs higher"
        " over a place (a tree's canopy) does not block it (the map's ground truth)",
    )
