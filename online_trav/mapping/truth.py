"""The grid's figures against a source's ground truth on the ground.

A source that knows what is traversable at every place (the synthetic world) hands the
session a ``GroundTruthOnGround``; each cell is counted once, with the value it had when it
left the window or, for the cells still in it, at the end. Cells never seen are not
counted (the figures are over known cells); cells whose ground truth is mixed (a border
runs through them) are ignored, as the image masks' 255 band is.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from online_trav.eval.metrics import ScoreHistogram
from online_trav.frames import IGNORE
from online_trav.mapping.grid import Cells


class GroundTruthOnGround(Protocol):
    def __call__(self, xy: np.ndarray) -> np.ndarray:
        """Codes (1 traversable, 0 not, 255 unknown) at points (N x 2) of the odometry
        frame's ground."""


def cell_truth(
    truth: GroundTruthOnGround, ij: np.ndarray, cell_m: float, samples: int
) -> np.ndarray:
    """Ground truth of cells (N x 2 world indices): sampled at ``samples`` x ``samples``
    points inside each; 1 or 0 where they all agree, 255 where they differ or any is
    unknown."""
    offsets = (np.arange(samples) + 0.5) / samples
    du, dv = np.meshgrid(offsets, offsets, indexing="ij")
    sub = np.stack([du.ravel(), dv.ravel()], 1)  # S x 2, in cells
    xy = (ij[:, None, :] + sub[None]) * cell_m  # N x S x 2
    codes = truth(xy.reshape(-1, 2)).reshape(len(ij), -1)
    out = np.full(len(ij), IGNORE, np.uint8)
    out[(codes == 1).all(axis=1)] = 1
    out[(codes == 0).all(axis=1)] = 0
    return out


class GridTruth:
    """Counts of known cells' scores by ground truth, for the grid's AUROC and MaxF."""

    def __init__(self, truth: GroundTruthOnGround, cell_m: float, samples: int, bins: int) -> None:
        self.truth = truth
        self.cell_m = cell_m
        self.samples = samples
        self.histogram = ScoreHistogram(bins)
        self.ignored = 0

    def count(self, cells: Cells) -> None:
        if not len(cells.value):
            return
        gt = cell_truth(self.truth, cells.ij, self.cell_m, self.samples)
        self.ignored += int((gt == IGNORE).sum())
        self.histogram.add(np.clip(cells.value, 0, 1), gt)

    def figures(self) -> dict:
        """AUROC, MaxF, AP and the rest over the counted cells, and how many there were."""
        h = self.histogram
        out = {
            "cells": h.pixels,
            "traversable_cells": int(h.pos.sum()),
            "ignored_cells": self.ignored,
        }
        if h.pos.sum() and h.neg.sum():
            out |= {k: round(float(v), 4) for k, v in h.metrics().items()}
        return out
