"""Position-free AUROC, and the figures of scores that know nothing but position.

Self-labels lie in the lower centre of the picture, so a model can score well by learning
where drivable ground usually is. The within-row AUROC cancels the row, not the column; the
position-free AUROC cancels both: it is the AUROC over (traversable, not traversable) pixel
pairs at *the same pixel location in two different frames*, pooled over locations and
weighted by each location's pair count. Any score that is a function of (row, column) alone
gets exactly 0.5; what it measures is what the model knows of the pixel in front of it that
its place in the picture does not tell.

A score map fixed per location (a position prior) is summed up by its pixels' totals per
location, so ``fixed_map_figures`` gives its AUROC, within-row AUROC and the rest exactly
from a ``LocationHistogram``'s totals, without a second pass over the frames.
"""

from __future__ import annotations

import numpy as np

from online_trav.eval.metrics import grouped_auroc, weighted_metrics
from online_trav.frames import IGNORE

POSITION_ONLY = 0.5
"""The position-free AUROC of any score that depends on (row, column) alone."""


def location_index(shape: tuple[int, int], grid: tuple[int, int]) -> np.ndarray:
    """The location (flat index on ``grid``) of each pixel of a frame of ``shape``: frames of
    another size map onto the grid by their relative position."""
    (h, w), (rows, cols) = shape, grid
    row = (np.arange(h) * rows) // h
    col = (np.arange(w) * cols) // w
    return row[:, None] * cols + col[None, :]


CALIBRATION_PIXELS = 1_000_000
"""Valid pixels whose scores place a location histogram's bin edges (about ten frames)."""


def quantile_edges(scores: np.ndarray, bins: int) -> np.ndarray:
    """``bins - 1`` inner bin edges at the quantiles of ``scores``: each bin then holds
    about as many pixels. Equal-width bins on [0, 1] tie every pair of a model whose scores
    sit in a narrow band (a bank readout's cosines near 1), which pulls the figure to 0.5;
    binning by any increasing function of the score leaves the ranking as it is."""
    return np.unique(np.quantile(scores, np.arange(1, bins) / bins))


class LocationHistogram:
    """Streaming position-free AUROC: traversable and not traversable pixels counted per
    location and score bin. The first frame's size is the grid unless ``grid`` is given (a
    coarser grid lets the column or row inside a cell leak back in; say how much where one
    is used). The bin edges are the score quantiles of the first ``calibrate`` valid pixels
    (0: equal bins on [0, 1]). Counts are int32 and wait in batches, as ``RowHistogram``'s
    do: one bincount over a 192 x 512 x 64-bin histogram costs more than a frame's pixels."""

    def __init__(
        self, bins: int, grid: tuple[int, int] | None = None, calibrate: int = CALIBRATION_PIXELS
    ):
        if bins < 2:
            raise ValueError(f"a location histogram needs >= 2 bins, got {bins}")
        self.bins = bins
        self.grid: tuple[int, int] | None = None
        self.edges: np.ndarray | None = None if calibrate else np.arange(1, bins) / bins
        self._calibrate = calibrate
        self._counts = np.zeros((2, 0, bins), dtype=np.int32)
        self._index: dict[tuple[int, int], np.ndarray] = {}
        self._raw: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # before the edges
        self._waiting: list[np.ndarray] = []
        self._waiting_cells = 0
        if grid is not None:
            self._start(grid)

    def _start(self, grid: tuple[int, int]) -> None:
        if grid[0] < 1 or grid[1] < 1:
            raise ValueError(f"a location grid needs >= 1 row and column, got {grid}")
        self.grid = (int(grid[0]), int(grid[1]))
        self._counts = np.zeros((2, self.locations, self.bins), dtype=np.int32)

    @property
    def locations(self) -> int:
        return 0 if self.grid is None else self.grid[0] * self.grid[1]

    def add(self, scores: np.ndarray, gt: np.ndarray) -> None:
        scores, gt = np.asarray(scores), np.asarray(gt)
        if scores.shape != gt.shape or scores.ndim != 2:
            raise ValueError(f"score shape {scores.shape} and ground truth {gt.shape} differ")
        if self.grid is None:
            self._start(gt.shape)
        index = self._index.get(gt.shape)
        if index is None:
            index = self._index[gt.shape] = location_index(gt.shape, self.grid)
        keep = gt != IGNORE
        self._raw.append((index[keep], scores[keep], gt[keep] == 1))
        if self.edges is None and sum(len(r[1]) for r in self._raw) < self._calibrate:
            return
        self._bin_raw()
        if self._waiting_cells >= self._counts.size:
            self._count()

    def _bin_raw(self) -> None:
        """Bin the pixels kept so far, placing the edges first if they are not yet."""
        if not self._raw:
            return
        if self.edges is None:
            self.edges = quantile_edges(np.concatenate([r[1] for r in self._raw]), self.bins)
        for location, score, positive in self._raw:
            cells = location * self.bins + np.searchsorted(self.edges, score, side="right")
            self._waiting.append(cells + self.locations * self.bins * positive)
            self._waiting_cells += cells.size
        self._raw = []

    def _count(self) -> None:
        self._bin_raw()
        if self._waiting:
            flat = np.bincount(np.concatenate(self._waiting), minlength=self._counts.size)
            self._counts += flat.reshape(self._counts.shape).astype(np.int32)
            self._waiting, self._waiting_cells = [], 0

    @property
    def pos(self) -> np.ndarray:
        """Traversable pixels per (location, score bin)."""
        self._count()
        return self._counts[1]

    @property
    def neg(self) -> np.ndarray:
        """Not traversable pixels per (location, score bin)."""
        self._count()
        return self._counts[0]

    def merge(self, other: LocationHistogram) -> None:
        """Add another histogram's counts: same bins, grid and score edges."""
        if other.bins != self.bins:
            raise ValueError(
                f"cannot merge location histograms of {other.bins} and {self.bins} bins"
            )
        theirs = np.stack([other.neg, other.pos])  # places their edges
        if other.grid is None:
            return
        if self.grid is None:
            self._start(other.grid)
        if other.grid != self.grid:
            raise ValueError(f"cannot merge location grids {other.grid} and {self.grid}")
        self._count()
        if self.edges is None:
            self.edges = other.edges
        if not np.array_equal(self.edges, other.edges):
            raise ValueError("cannot merge location histograms binned at other score edges")
        self._counts += theirs

    def auroc(self) -> float | None:
        """The position-free AUROC, or None while no location holds both classes."""
        return grouped_auroc(self.pos, self.neg)

    def totals(self) -> tuple[np.ndarray, np.ndarray]:
        """Traversable and not traversable pixels per location, as (rows, cols) maps: what a
        score fixed per location is scored on."""
        shape = self.grid or (0, 0)
        return self.pos.sum(axis=1).reshape(shape), self.neg.sum(axis=1).reshape(shape)


def fixed_map_figures(score_map: np.ndarray, pos: np.ndarray, neg: np.ndarray) -> dict:
    """Every figure of a score that depends on the pixel location alone (``score_map``, on
    the grid of the per-location totals ``pos`` and ``neg``), exactly: AUROC and the rest
    from the locations sorted by score, the within-row AUROC per grid row, position-free 0.5.
    """
    if score_map.shape != pos.shape:
        raise ValueError(f"a score map of {score_map.shape} for locations {pos.shape}")
    metrics = weighted_metrics(score_map.ravel(), pos.ravel(), neg.ravel())
    return {
        "auroc": metrics.pop("auroc"),
        "within_row_auroc": _within_row_of_map(score_map, pos, neg),
        "position_free_auroc": POSITION_ONLY if (pos * neg).sum() else None,
        **metrics,
    }


def _within_row_of_map(score_map: np.ndarray, pos: np.ndarray, neg: np.ndarray) -> float | None:
    """The within-row AUROC of a per-location score: each row's locations put in the order of
    their scores (tied ones in one bin), then ranked within rows as ``RowHistogram``'s are."""
    rows, cols = score_map.shape
    order = np.argsort(score_map, axis=1, kind="stable")
    ordered = np.take_along_axis(score_map, order, axis=1)
    steps = np.diff(ordered, axis=1, prepend=ordered[:, :1]) != 0
    rank = np.empty_like(order)
    np.put_along_axis(rank, order, np.cumsum(steps, axis=1), axis=1)
    cell = (np.arange(rows)[:, None] * cols + rank).ravel()
    by_row = [np.bincount(cell, weights=c.ravel(), minlength=rows * cols).reshape(rows, cols)
              for c in (pos, neg)]
    return grouped_auroc(*by_row)


def position_prior(pos: np.ndarray, neg: np.ndarray) -> np.ndarray:
    """The 2-D position prior: P(traversable | location), fitted on the counted frames
    (locations never seen valid score 0)."""
    total = pos + neg
    return np.divide(pos, total, out=np.zeros(pos.shape), where=total > 0)


def label_frequency(masks, grid: tuple[int, int]) -> np.ndarray:
    """The label-position prior on ``grid``: how often each location is a positive among PU
    masks (1 positive, 0 unlabeled, 255 ignore) of any size; it never sees an image."""
    positives = np.zeros(grid[0] * grid[1])
    seen = np.zeros(grid[0] * grid[1])
    count = 0
    for mask in masks:
        mask = np.asarray(mask)
        index = location_index(mask.shape, grid).ravel()
        positives += np.bincount(index, weights=(mask == 1).ravel(), minlength=positives.size)
        seen += np.bincount(index, minlength=seen.size)
        count += 1
    if not count:
        raise ValueError("the label-position prior needs at least one label mask")
    return (positives / np.maximum(seen, 1)).reshape(grid)
