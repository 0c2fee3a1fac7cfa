"""Wheel-terrain contact points of the future trajectory, in the labelled frame's LiDAR frame.

The vehicle drove over the ground under its wheels, so those points, seen from the earlier
frame, are the positive evidence. Geometry (track width, axle offsets, ground height) comes
from ``VehicleConfig`` so that labels match the vehicle the synthetic world renders.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from online_trav.config import VehicleConfig

LEFT, RIGHT = 0, 1


def axle_offsets(vehicle: VehicleConfig, axles: Sequence[str]) -> np.ndarray:
    """Contact points of each axle in the vehicle's own LiDAR frame: (A, 2 sides, 3)."""
    half = vehicle.track_width / 2.0
    xs = {"front": vehicle.front_axle_x, "rear": vehicle.rear_axle_x}
    unknown = [a for a in axles if a not in xs]
    if unknown:
        raise ValueError(f"labeling.axles: unknown axle(s) {unknown}; expected front or rear")
    return np.array(
        [[[xs[a], half, vehicle.ground_z], [xs[a], -half, vehicle.ground_z]] for a in axles]
    )


def wheel_contacts(
    T_world_lidar: np.ndarray,
    trajectory: np.ndarray,
    vehicle: VehicleConfig,
    axles: Sequence[str],
) -> np.ndarray:
    """Left and right contacts of each pose of ``trajectory`` (M x 4 x 4, ``T_world_lidar``),
    expressed in the LiDAR frame of ``T_world_lidar``: shape (A axles, M poses, 2 sides, 3)."""
    trajectory = np.asarray(trajectory, dtype=np.float64).reshape(-1, 4, 4)
    rel = np.linalg.inv(np.asarray(T_world_lidar, dtype=np.float64)) @ trajectory
    local = axle_offsets(vehicle, axles)
    return np.einsum("mij,asj->amsi", rel[:, :3, :3], local) + rel[None, :, None, :3, 3]
