"""Foreground predictor: scores each new frame with the newest published model and records
which model version scored it. It never waits for the trainer."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from online_trav.model.inference import TracedCells
from online_trav.online.snapshots import SnapshotBoard, SnapshotInfo


@dataclass
class Scored:
    """One frame's score and what produced it; ``features`` are the encoder features
    (d x h x w, float16) the fast path of online learning trains on once a label exists
    (None where the score does not read the cells: the encoder is not run then)."""

    score: np.ndarray
    info: SnapshotInfo
    features: np.ndarray | None


class Predictor:
    """``traced``: score with the board's traced graphs (traced on the first frame, or
    ahead of it by ``warm_up``); else with the eager model, whatever the board holds."""

    def __init__(self, board: SnapshotBoard, traced: bool = True) -> None:
        info, model = board.newest(than=-1)
        if model is None:
            raise ValueError("the snapshot board has no model yet; publish one first")
        self.board = board
        self.info: SnapshotInfo = info
        self.model: torch.nn.Module = model  # the snapshot that scored last
        self.cells: TracedCells | None = None  # and its traced graph
        self.traced = traced
        self._untraced = traced  # still to trace (on the first frame)

    @property
    def version(self) -> int:
        return self.info.version

    def warm_up(self, image: np.ndarray) -> None:
        """Trace the board's graphs for frames like ``image`` now (about 1 s for the default
        model), so that the first frame scored does not pay for it."""
        if self._untraced:
            with torch.no_grad():
                sample = self.model.prepare(image)
            self.board.trace(sample)
            self._untraced = False

    def predict(self, image: np.ndarray) -> Scored:
        """H x W traversability in [0, 1], with the snapshot and the features behind it.
        Where the score is the local branch's alone, the branch alone runs: the encoder
        took most of a score's time (docs/measurements.md)."""
        self.warm_up(image)
        with self.board.lease() as snapshot, torch.inference_mode():
            cells = snapshot.cells if self.traced else None
            self.model, self.info, self.cells = snapshot.model, snapshot.info, cells
            if not snapshot.model.reads_cells:
                score = snapshot.model.score(image, local=snapshot.branch)
                return Scored(score[0].numpy(), self.info, None)
            score, features = snapshot.model.score_with_features(image, cells=cells)
        return Scored(score[0].numpy(), self.info, features[0].to(torch.float16).cpu().numpy())
