"""The live session a vehicle driver pushes frames into.

It owns the odometry and the viewer (the labeler, replay memory, trainer and predictor join
it with online learning); ``online-trav stream`` is a thin loop over it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from online_trav.config import Config
from online_trav.frames import Frame
from online_trav.odometry import Odometry
from online_trav.viz import Viewer


@dataclass
class FrameResult:
    """What the session made of one pushed frame."""

    index: int
    pose: np.ndarray | None
    latency_ms: float


@dataclass
class SessionStats:
    frames: int = 0
    posed: int = 0
    distance_m: float = 0.0
    first_time: float | None = None
    last_time: float | None = None
    latencies_ms: list[float] = field(default_factory=list)


class Session:
    def __init__(self, config: Config, viewer: Viewer | None = None) -> None:
        self.config = config
        self.viewer = viewer
        self.odometry = Odometry(config.odometry)
        self.stats = SessionStats()
        self._last_position: np.ndarray | None = None
        self._started = time.perf_counter()

    def push(self, frame: Frame) -> FrameResult:
        start = time.perf_counter()
        pose = self.odometry.update(frame)
        if self.viewer is not None:
            self.viewer.log_frame(frame, pose)
        stats = self.stats
        stats.frames += 1
        stats.first_time = frame.time if stats.first_time is None else stats.first_time
        stats.last_time = frame.time
        if pose is not None:
            stats.posed += 1
            if self._last_position is not None:
                stats.distance_m += float(np.linalg.norm(pose[:3, 3] - self._last_position))
            self._last_position = pose[:3, 3].copy()
        latency = (time.perf_counter() - start) * 1e3
        stats.latencies_ms.append(latency)
        return FrameResult(frame.index, pose, latency)

    def close(self) -> dict:
        """Stop everything the session owns and return its summary."""
        if self.viewer is not None:
            self.viewer.close()
        stats = self.stats
        wall = time.perf_counter() - self._started
        sensor = (stats.last_time - stats.first_time) if stats.frames > 1 else 0.0
        lat = np.array(stats.latencies_ms) if stats.latencies_ms else np.zeros(1)
        final = self.odometry.icp.last_pose
        return {
            "frames": stats.frames,
            "posed": stats.posed,
            "distance_m": round(stats.distance_m, 3),
            "final_position_m": final[:3, 3].round(3).tolist(),
            "final_heading_deg": round(float(np.degrees(np.arctan2(final[1, 0], final[0, 0]))), 3),
            "odometry_jumps": self.odometry.jumps,
            "latency_ms": {
                "p50": round(float(np.percentile(lat, 50)), 2),
                "p95": round(float(np.percentile(lat, 95)), 2),
            },
            "wall_s": round(wall, 3),
            "realtime_factor": round(sensor / wall, 3) if wall > 0 and sensor > 0 else None,
        }
