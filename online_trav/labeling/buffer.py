"""Trajectory buffer: holds each frame until the future it is labelled from has been driven.

Only frames still waiting for their horizon are kept (with their poses), so memory is
bounded by the horizon, whatever the length of the stream. With a provisional horizon,
each frame is also emitted once that shorter future exists (``Ready.provisional``), and
again, final, once its full horizon does.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from itertools import islice

import numpy as np

from online_trav.config import LabelingConfig
from online_trav.frames import Frame


@dataclass
class Pending:
    """A frame waiting for its future, with its pose and the path length driven up to it;
    ``broken`` says why its future cannot be trusted (an odometry jump inside it)."""

    frame: Frame
    pose: np.ndarray | None
    odometer: float
    broken: str | None = None
    provisional_done: bool = False  # emitted (or passed over) at the provisional horizon


@dataclass
class Ready:
    """A frame whose future is known: ``future`` holds the poses after it (F x 4 x 4);
    ``complete``: the horizon it was emitted for was driven (False: flushed at the end of
    the stream); ``provisional``: that horizon is the provisional one, a final emission of
    the frame follows."""

    frame: Frame
    pose: np.ndarray | None
    future: np.ndarray
    complete: bool
    broken: str | None = None
    provisional: bool = False


class TrajectoryBuffer:
    """Emits frames in order once ``horizon`` later frames (or the time or distance cap) exist.

    Frames without a pose pass through in order; they contribute no future pose to others.
    With ``provisional`` > 0 (fewer than the horizon), every frame is emitted first once
    that many later frames exist (``Ready.provisional``, its future cut there), unless its
    future is broken by then or the caps complete it first. Each push returns the final
    emissions before the provisional ones, each kind oldest first (so in frame order).
    """

    def __init__(self, config: LabelingConfig, provisional: int = 0) -> None:
        self.config = config
        self.provisional = provisional if 0 < provisional < config.horizon else 0
        self._pending: deque[Pending] = deque()
        self._odometer = 0.0
        self._last_position: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self._pending)

    def push(self, frame: Frame, pose: np.ndarray | None, broken: str | None = None) -> list[Ready]:
        """Add the newest frame; return the frames whose horizon it completes, oldest first.
        ``broken`` (why this pose is wrong) marks it and every waiting frame whose future
        reaches it, so none of them is labelled from it."""
        if pose is not None:
            pose = np.asarray(pose, dtype=np.float64)
            if pose.shape != (4, 4) or not np.isfinite(pose).all():
                raise ValueError(f"frame {frame.index}: pose must be a finite 4x4 matrix")
            if self._last_position is not None:
                self._odometer += float(np.linalg.norm(pose[:3, 3] - self._last_position))
            self._last_position = pose[:3, 3].copy()
        newest = Pending(frame, pose, self._odometer, broken)
        if broken is not None:
            for waiting in self._pending:
                if waiting.broken is None and not self._beyond_caps(waiting, newest):
                    waiting.broken = broken
        self._pending.append(newest)
        ready = []
        while self._pending and self._head_complete():
            ready.append(self._emit(complete=True))
        if self.provisional:
            ready += self._provisionals()
        return ready

    def flush(self) -> list[Ready]:
        """The frames still waiting at the end of a stream, each with the future it has."""
        ready = []
        while self._pending:
            ready.append(self._emit(complete=False))
        return ready

    def _beyond_caps(self, head: Pending, later: Pending) -> bool:
        cfg = self.config
        elapsed = later.frame.time - head.frame.time
        too_late = cfg.max_seconds is not None and elapsed > cfg.max_seconds
        too_far = cfg.max_metres is not None and later.odometer - head.odometer > cfg.max_metres
        return too_late or too_far

    def _head_complete(self) -> bool:
        head, newest = self._pending[0], self._pending[-1]
        return len(self._pending) > self.config.horizon or self._beyond_caps(head, newest)

    def _future(self, at: int, count: int) -> np.ndarray:
        """The poses of up to ``count`` frames after the waiting frame ``at`` (F x 4 x 4),
        within the caps."""
        waiting, future = self._pending[at], []
        for later in islice(self._pending, at + 1, at + 1 + count):
            if self._beyond_caps(waiting, later):
                break
            if later.pose is not None:
                future.append(later.pose)
        return np.array(future).reshape(-1, 4, 4)

    def _emit(self, complete: bool) -> Ready:
        poses = self._future(0, self.config.horizon)
        head = self._pending.popleft()
        return Ready(head.frame, head.pose, poses, complete, head.broken)

    def _provisionals(self) -> list[Ready]:
        """The frames that now have ``provisional`` later frames, oldest first (one a push:
        the frame that many before the newest). A frame whose future is broken by then
        gets none: its final label is empty anyway."""
        ready = []
        for at in range(len(self._pending) - self.provisional):
            waiting = self._pending[at]
            if waiting.provisional_done:
                continue
            waiting.provisional_done = True
            if waiting.broken is None:
                future = self._future(at, self.provisional)
                ready.append(
                    Ready(waiting.frame, waiting.pose, future, True, None, provisional=True)
                )
        return ready
