"""Pairing live camera images with LiDAR scans by header stamp.

Each image gets the scan nearest in stamp within a tolerance, like the ``rosbag:`` source
pairs by bag time; a scan may serve several images. Scans arrive in stamp order, so an
image's nearest scan is known once a scan at or after its stamp has come; an image whose
scan is late (or lost) waits at most ``wait_s`` and then takes the best scan so far, or
none. Images leave in the order they came.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any


@dataclass
class Stamped:
    stamp: float  # header stamp, seconds
    item: Any
    arrival: float = 0.0  # monotonic seconds when it came in


class StampPairer:
    def __init__(self, tolerance_s: float, wait_s: float) -> None:
        self.tolerance_s = tolerance_s
        self.wait_s = wait_s
        self._images: deque[Stamped] = deque()
        self._scans: deque[Stamped] = deque()
        self.unpaired = 0  # images released without a scan

    def add_image(self, image: Stamped) -> None:
        self._images.append(image)

    def add_scan(self, scan: Stamped) -> None:
        if self._scans and scan.stamp < self._scans[-1].stamp:
            return  # out of order: the scan it follows was nearer to every later image
        self._scans.append(scan)

    def ready(self, now: float) -> list[tuple[Stamped, Stamped | None]]:
        """The images whose scan is decided, each with it (None: no scan within the
        tolerance), oldest first."""
        out = []
        while self._images:
            image = self._images[0]
            later = next((s for s in self._scans if s.stamp >= image.stamp), None)
            if later is None and now - image.arrival < self.wait_s:
                break
            self._images.popleft()
            earlier = next((s for s in reversed(self._scans) if s.stamp < image.stamp), None)
            near = [s for s in (earlier, later) if s is not None]
            best = min(near, key=lambda s: abs(s.stamp - image.stamp), default=None)
            if best is not None and abs(best.stamp - image.stamp) > self.tolerance_s:
                best = None
            self.unpaired += best is None
            out.append((image, best))
            self._forget_scans(image.stamp)
        return out

    def _forget_scans(self, released: float) -> None:
        """Drop the scans too old for any later image (images come in stamp order)."""
        while self._scans and self._scans[0].stamp < released - self.tolerance_s:
            self._scans.popleft()

    def __len__(self) -> int:
        return len(self._images)
