"""The records of a frame in the live loop: what ``Session.push`` returns for it, and what
travels with it from its score through odometry to its bookkeeping."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from online_trav.frames import Frame
from online_trav.mapping.points import ScoredPoints
from online_trav.online.predictor import Scored
from online_trav.online.snapshots import SnapshotInfo


@dataclass
class Prediction:
    """What the session made of one pushed frame."""

    index: int
    score: np.ndarray | None
    model_version: int | None
    pose: np.ndarray | None
    latency_ms: float | None
    labeled: int = 0
    snapshot: SnapshotInfo | None = None  # head and encoder steps behind the score


@dataclass
class InFlight:
    """A frame between its score and its bookkeeping, as the odometry and bookkeeping stages
    hand it on."""

    frame: Frame
    scored: Scored | None
    latency_ms: float | None
    pushed: float  # perf_counter() when it was pushed
    pose: np.ndarray | None = None
    odometry_ms: float = 0.0
    points: ScoredPoints | None = None  # its points in the grid, for the viewer
