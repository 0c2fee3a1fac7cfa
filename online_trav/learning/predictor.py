"""Foreground predictor: scores each new frame with the newest published model and records
which model version scored it. It never waits for the trainer."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from online_trav.learning.snapshots import SnapshotBoard, SnapshotInfo


@dataclass
class Scored:
    """One frame's score and what produced it; ``features`` are the encoder features
    (d x h x w, float16) the fast path of online learning trains on once a label exists."""

    score: np.ndarray
    info: SnapshotInfo
    features: np.ndarray


class Predictor:
    def __init__(self, board: SnapshotBoard) -> None:
        self.board = board
        self.info = SnapshotInfo(version=-1)
        self.model: torch.nn.Module | None = None
        if self.refresh() < 0:
            raise ValueError("the snapshot board has no model yet; publish one first")

    @property
    def version(self) -> int:
        return self.info.version

    def refresh(self) -> int:
        """Switch to the newest snapshot when there is one; returns the version in use."""
        info, model = self.board.newest(than=self.info.version)
        if model is not None:
            self.model, self.info = model, info
        return self.info.version

    def predict(self, image: np.ndarray) -> Scored:
        """H x W traversability in [0, 1], with the snapshot and the features behind it."""
        self.refresh()
        with torch.inference_mode():
            score, features = self.model.score_with_features(image)
        return Scored(score[0].numpy(), self.info, features[0].to(torch.float16).cpu().numpy())
