"""Foreground predictor: scores each new frame with the newest published model and records
which model version scored it. It never waits for the trainer."""

from __future__ import annotations

import numpy as np
import torch

from online_trav.learning.snapshots import SnapshotBoard


class Predictor:
    def __init__(self, board: SnapshotBoard) -> None:
        self.board = board
        self.version = -1
        self.model: torch.nn.Module | None = None
        if self.refresh() < 0:
            raise ValueError("the snapshot board has no model yet; publish one first")

    def refresh(self) -> int:
        """Switch to the newest snapshot when there is one; returns the version in use."""
        version, model = self.board.newest(than=self.version)
        if model is not None:
            self.model, self.version = model, version
        return self.version

    def predict(self, image: np.ndarray) -> tuple[np.ndarray, int]:
        """(H x W traversability in [0, 1], model version that produced it)."""
        version = self.refresh()
        with torch.inference_mode():
            score = self.model.score(image)[0].numpy()
        return score, version
