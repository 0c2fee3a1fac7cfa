"""What a session counts while it runs: frames, labels, distance, latencies and the time of
each foreground stage, and the percentiles the summary gives of them."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from online_trav.frames import Frame, LabeledFrame


@dataclass
class SessionStats:
    frames: int = 0
    posed: int = 0
    labeled: int = 0
    """Final labels (the full horizon, or what the end of the stream left)."""
    provisional_labels: int = 0
    """Provisional labels (``labeling.provisional_horizon``), each replaced by a final one."""
    unscored: list[int] = field(default_factory=list)
    """Indices of the frames not scored (stale in real time), for diagnosis."""
    replay_frames: int = 0
    distance_m: float = 0.0
    first_time: float | None = None
    last_time: float | None = None
    latencies_ms: list[float] = field(default_factory=list)
    settle_ms: list[float] = field(default_factory=list)
    """Per frame, from push to the end of its bookkeeping (queue wait included)."""
    first_push: float | None = None
    last_push: float | None = None
    stage_ms: dict[str, list[float]] = field(default_factory=dict)
    """Time per frame of each stage (predict, evaluate, odometry, labeling, replay, viewer,
    bookkeeping, total): what real time is spent on."""
    last_position: np.ndarray | None = None

    @property
    def skipped_predictions(self) -> int:
        return len(self.unscored)

    def lap(self, stage: str, since: float) -> float:
        """Record the time of ``stage`` that began at ``since``; returns now."""
        now = time.perf_counter()
        self.record(stage, (now - since) * 1e3)
        return now

    def record(self, stage: str, ms: float) -> None:
        self.stage_ms.setdefault(stage, []).append(ms)

    def count(
        self,
        frame: Frame,
        pose: np.ndarray | None,
        latency: float | None,
        labeled: list[LabeledFrame],
    ) -> None:
        """One settled frame: its labels, its sensor time, its latency and the distance to
        the pose before."""
        self.frames += 1
        provisional = sum(item.provisional for item in labeled)
        self.labeled += len(labeled) - provisional
        self.provisional_labels += provisional
        self.first_time = frame.time if self.first_time is None else self.first_time
        self.last_time = frame.time
        if latency is not None:  # frames not scored (stale in real time) have no latency
            self.latencies_ms.append(latency)
        if pose is not None:
            self.posed += 1
            if self.last_position is not None:
                self.distance_m += float(np.linalg.norm(pose[:3, 3] - self.last_position))
            self.last_position = pose[:3, 3].copy()


def stage_percentiles(stage_ms: dict[str, list[float]], first: int = 0) -> dict[str, dict]:
    """p50 and p95 (ms) of each foreground stage over the frames from ``first`` on."""
    return {stage: percentiles(ms[first:]) for stage, ms in stage_ms.items() if len(ms) > first}


def index_runs(indices: list[int]) -> list[list[int]]:
    """Frame indices as [first, last] runs of consecutive ones: which frames went unscored,
    short enough for the summary of a long drive."""
    runs: list[list[int]] = []
    for index in indices:
        if runs and index == runs[-1][1] + 1:
            runs[-1][1] = index
        else:
            runs.append([index, index])
    return runs


def percentiles(ms) -> dict[str, float]:
    """p50 and p95 of a series of times (ms), rounded for the summary."""
    return {f"p{q}": round(float(np.percentile(ms, q)), 2) for q in (50, 95)}
