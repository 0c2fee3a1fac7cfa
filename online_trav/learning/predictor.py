"""Foreground predictor: scores each new frame with the newest published weights and
records which model version scored it. It never waits for the trainer."""

from __future__ import annotations

import numpy as np
import torch

from online_trav.config import ModelConfig
from online_trav.learning.snapshots import SnapshotBoard
from online_trav.model import TravModel


class Predictor:
    def __init__(self, cfg: ModelConfig, board: SnapshotBoard) -> None:
        # channels-last weights run the convolutions about 15% faster on CPU (1 thread,
        # 192 x 512 frame: 147 -> 127 ms); loading a snapshot keeps the layout
        model = TravModel(cfg.model_copy(update={"weights": None})).eval()
        self.model = model.to(memory_format=torch.channels_last)
        self.board = board
        self.version = -1
        self.refresh()

    def refresh(self) -> int:
        """Load the newest snapshot when there is one; returns the version in use."""
        version, state = self.board.newest(than=self.version)
        if state is not None:
            self.model.load_state_dict(state)
            self.version = version
        return self.version

    def predict(self, image: np.ndarray) -> tuple[np.ndarray, int]:
        """(H x W traversability in [0, 1], model version that produced it)."""
        version = self.refresh()
        with torch.inference_mode():
            score = self.model.score(image)[0].numpy()
        return score, version
