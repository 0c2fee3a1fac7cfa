"""Real-time pacing of a recorded stream: frames are released on the sensor clock, and a
frame the process could only reach late is marked stale so the session skips scoring it
(labels and odometry still need it)."""

from __future__ import annotations

import time


class RealtimePacer:
    def __init__(self, stale_after_s: float) -> None:
        self.stale_after_s = stale_after_s
        self._origin: tuple[float, float] | None = None  # (wall, sensor) at the first frame

    def wait(self, sensor_time: float) -> bool:
        """Sleep until the frame's time comes; True when it is still fresh."""
        now = time.monotonic()
        if self._origin is None:
            self._origin = (now, sensor_time)
            return True
        due = self._origin[0] + (sensor_time - self._origin[1])
        if now < due:
            time.sleep(due - now)
            return True
        return now - due <= self.stale_after_s
