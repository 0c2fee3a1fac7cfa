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
        """Codes (1 traversable, 0 not, 255 unknown) at points (N x 2) of the world's
        ground (the LiDAR frame at frame 0: where odometry starts)."""


def cell_truth(
    truth: GroundTruthOnGround,
    ij: np.ndarray,
    cell_m: float,
    samples: int,
    T_world_odometry: np.ndarray | None = None,
) -> np.ndarray:
    """Ground truth of cells (N x 2 world indices): sampled at ``samples`` x ``samples``
    points inside each; 1 or 0 where they all agree, 255 where they differ or any is
    unknown."""
    offsets = (np.arange(samples) + 0.5) / samples
    du, dv = np.meshgrid(offsets, offsets, indexing="ij")
    sub = np.stack([du.ravel(), dv.ravel()], 1)  # S x 2, in cells
    xy = ((ij[:, None, :] + sub[None]) * cell_m).reshape(-1, 2)  # N S x 2
    if T_world_odometry is not None:  # odometry's frame placed in the world's
        xy = xy @ T_world_odometry[:2, :2].T + T_world_odometry[:2, 3]
    codes = truth(xy).reshape(len(ij), -1)
    out = np.full(len(ij), IGNORE, np.uint8)
    out[(codes == 1).all(axis=1)] = 1
    out[(codes == 0).all(axis=1)] = 0
    return out


class GridTruth:
    """Counts of known cells' scores by ground truth, for the grid's AUROC and MaxF.

    The grid lies in the odometry frame, which drifts from the world's. Each count is
    made twice: ``aligned``, with the odometry frame placed in the world by the frame that
    hands the cells over (its ground-truth pose times the inverse of its odometry pose), so
    that it measures the map around the vehicle as a planner reads it, relative to the
    vehicle; and ``world``, with the odometry frame taken as the world (the map's
    absolute place, odometry's drift since frame 0 included)."""

    def __init__(self, truth: GroundTruthOnGround, cell_m: float, samples: int, bins: int) -> None:
        self.truth = truth
        self.cell_m = cell_m
        self.samples = samples
        self.histograms = {"aligned": ScoreHistogram(bins), "world": ScoreHistogram(bins)}
        self.ignored = {"aligned": 0, "world": 0}

    def count(self, cells: Cells, T_world_odometry: np.ndarray | None) -> None:
        """Count cells handed over at a frame whose odometry frame lies at
        ``T_world_odometry`` in the world (None: unknown, counted as the world)."""
        if not len(cells.value):
            return
        value = np.clip(cells.value, 0, 1)
        for name, align in (("aligned", T_world_odometry), ("world", None)):
            gt = cell_truth(self.truth, cells.ij, self.cell_m, self.samples, align)
            self.ignored[name] += int((gt == IGNORE).sum())
            self.histograms[name].add(value, gt)

    def figures(self) -> dict:
        """AUROC, MaxF, AP and the rest over the counted cells (aligned), the same
        figures in the world's frame (``world``), and how many cells there were."""
        out = _figures(self.histograms["aligned"], self.ignored["aligned"])
        out["world"] = _figures(self.histograms["world"], self.ignored["world"])
        return out


def _figures(h: ScoreHistogram, ignored: int) -> dict:
    out = {"cells": h.pixels, "traversable_cells": int(h.pos.sum()), "ignored_cells": ignored}
    if h.pos.sum() and h.neg.sum():
        out |= {k: round(float(v), 4) for k, v in h.metrics().items()}
    return out
