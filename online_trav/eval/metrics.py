"""Pixel-wise metrics of a traversability score against ground truth.

KITTI road benchmark definitions: AUROC, MaxF (the largest F1 over thresholds), average
precision (sum of precision times recall increments, as scikit-learn), and PRE, REC, FPR,
FNR at the MaxF threshold. Pixels with ground truth 255 are ignored. ``ScoreHistogram`` is
the streaming form (constant memory: counts of positives and negatives in fine score bins,
exact up to the bin width); ``exact_metrics`` sorts every score.
"""

from __future__ import annotations

import numpy as np

from online_trav.frames import IGNORE

METRIC_KEYS = ("auroc", "maxf", "ap", "pre", "rec", "fpr", "fnr", "threshold")


def valid_pixels(scores: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(scores, is-positive) of the pixels whose ground truth is not ignore."""
    scores, gt = np.asarray(scores), np.asarray(gt)
    if scores.shape != gt.shape:
        raise ValueError(f"score shape {scores.shape} differs from ground truth {gt.shape}")
    keep = gt != IGNORE
    return scores[keep].ravel(), gt[keep].ravel() == 1


def metrics_from_counts(tp: np.ndarray, fp: np.ndarray, thresholds: np.ndarray) -> dict[str, float]:
    """Metrics from cumulative true/false positives at descending thresholds (one entry per
    distinct threshold, the last one accepting every pixel)."""
    pos, neg = tp[-1], fp[-1]
    if pos == 0 or neg == 0:
        raise ValueError(f"metrics need both classes: {int(pos)} positive, {int(neg)} negative")
    tpr, fpr = np.r_[0.0, tp / pos], np.r_[0.0, fp / neg]
    auroc = float(np.trapezoid(tpr, fpr))
    precision = tp / np.maximum(tp + fp, 1)
    recall = tp / pos
    ap = float(np.sum(np.diff(np.r_[0.0, recall]) * precision))
    f1 = 2 * precision * recall / np.maximum(precision + recall, np.finfo(float).tiny)
    best = int(np.argmax(f1))
    fn = pos - tp[best]
    return {
        "auroc": auroc,
        "maxf": float(f1[best]),
        "ap": ap,
        "pre": float(precision[best]),
        "rec": float(recall[best]),
        "fpr": float(fp[best] / neg),
        "fnr": float(fn / pos),
        "threshold": float(thresholds[best]),
    }


def weighted_metrics(s: np.ndarray, pos: np.ndarray, neg: np.ndarray) -> dict[str, float]:
    """All metrics of scores ``s`` that stand for ``pos`` positives and ``neg`` negatives
    each (a pixel is one of one class; a location of a fixed score map, its totals)."""
    order = np.argsort(-s, kind="mergesort")
    s = s[order]
    last_of_tie = np.r_[np.flatnonzero(np.diff(s)), s.size - 1]
    tp = np.cumsum(pos[order], dtype=np.float64)[last_of_tie]
    fp = np.cumsum(neg[order], dtype=np.float64)[last_of_tie]
    return metrics_from_counts(tp, fp, s[last_of_tie])


def exact_metrics(scores: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    """All metrics from every pixel's score (memory grows with the pixel count)."""
    s, y = valid_pixels(scores, gt)
    return weighted_metrics(s, y, ~y)


def score_bins(s: np.ndarray, bins: int) -> np.ndarray:
    """The bin of each score in [0, 1] among ``bins`` equal bins (1 falls in the last)."""
    return np.clip((s * bins).astype(np.int64), 0, bins - 1)


def binned_counts(s: np.ndarray, y: np.ndarray, bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Positives and negatives per score bin of valid pixels, in one pass (a single
    bincount over bin + bins * class)."""
    counts = np.bincount(score_bins(s, bins) + bins * y, minlength=2 * bins)
    return counts[bins:], counts[:bins]


class ScoreHistogram:
    """Streaming metrics: positives and negatives counted in ``bins`` equal score bins on
    [0, 1]; a bin's lower edge is its threshold."""

    def __init__(self, bins: int):
        if bins < 2:
            raise ValueError(f"a score histogram needs >= 2 bins, got {bins}")
        self.bins = bins
        self.pos = np.zeros(bins, dtype=np.int64)
        self.neg = np.zeros(bins, dtype=np.int64)

    def add(self, scores: np.ndarray, gt: np.ndarray) -> None:
        self.add_counts(*binned_counts(*valid_pixels(scores, gt), self.bins))

    def add_counts(self, pos: np.ndarray, neg: np.ndarray) -> None:
        """Add counts that ``binned_counts`` made at this histogram's bins: one binning of a
        frame then feeds every histogram of that size (the prequential figures keep six)."""
        self.pos += pos
        self.neg += neg

    def merge(self, other: ScoreHistogram) -> None:
        if other.bins != self.bins:
            raise ValueError(f"cannot merge histograms of {other.bins} and {self.bins} bins")
        self.pos += other.pos
        self.neg += other.neg

    @property
    def pixels(self) -> int:
        return int(self.pos.sum() + self.neg.sum())

    def metrics(self) -> dict[str, float]:
        occupied = np.flatnonzero((self.pos + self.neg)[::-1])
        tp = np.cumsum(self.pos[::-1]).astype(np.float64)[occupied]
        fp = np.cumsum(self.neg[::-1]).astype(np.float64)[occupied]
        edges = (self.bins - 1 - occupied) / self.bins
        return metrics_from_counts(tp, fp, edges)


def grouped_auroc(pos: np.ndarray, neg: np.ndarray) -> float | None:
    """AUROC over (positive, negative) pairs within each group (a row of ``pos`` and ``neg``,
    counts per ascending score bin), pooled and weighted by each group's pair count; ties
    count half. None while no group holds both classes. The within-row AUROC groups by image
    row, the position-free AUROC by pixel location."""
    pairs = float((pos.sum(axis=1).astype(np.float64) * neg.sum(axis=1)).sum())
    if pairs == 0:
        return None
    below = np.cumsum(neg, axis=1, dtype=np.float64) - neg  # negatives in lower bins
    concordant = (pos.astype(np.float64) * (below + 0.5 * neg)).sum()
    return float(concordant / pairs)


def row_prior(height: int, width: int) -> np.ndarray:
    """Reference score: the normalised image row (bottom 1, top 0): nearer is more likely
    ground the vehicle can drive on, which is all a camera-only prior knows."""
    rows = np.linspace(0.0, 1.0, height) if height > 1 else np.ones(1)
    return np.repeat(rows[:, None], width, axis=1)


def row_prior_counts(gt: np.ndarray, bins: int) -> tuple[np.ndarray, np.ndarray]:
    """``binned_counts`` of the row prior's scores on ``gt``, from counts per row: every
    pixel of a row has the row's score, so one bincount over the rows replaces one over the
    pixels (the prequential figures bin the prior of every frame streamed)."""
    gt = np.asarray(gt)
    idx = score_bins(row_prior(gt.shape[0], 1)[:, 0], bins)
    positive = gt == 1
    negative = (gt != IGNORE) & ~positive
    pos, neg = np.zeros(bins, np.int64), np.zeros(bins, np.int64)
    np.add.at(pos, idx, positive.sum(axis=1))
    np.add.at(neg, idx, negative.sum(axis=1))
    return pos, neg


def row_cells(scores: np.ndarray, gt: np.ndarray, rows: int, bins: int) -> np.ndarray:
    """The cell of each valid pixel of a frame among 2 x ``rows`` x ``bins`` counts (class,
    not traversable first; image row; score bin) as one flat index. The frame's rows map
    onto ``rows`` by their relative height. Cells at ``bins`` floor-divided by ``bins //
    coarse`` are the cells at ``coarse`` bins, so one pass over the pixels feeds both."""
    scores, gt = np.asarray(scores), np.asarray(gt)
    if scores.shape != gt.shape or scores.ndim != 2:
        raise ValueError(f"score shape {scores.shape} and ground truth {gt.shape} differ")
    h = gt.shape[0]
    row = (np.arange(h) * rows) // h
    keep = gt != IGNORE
    cell = (row[:, None] * bins + score_bins(scores, bins))[keep]
    return cell + rows * bins * (gt[keep] == 1)


def cell_counts(cells: np.ndarray, rows: int, bins: int) -> np.ndarray:
    """Counts of ``row_cells`` as a (2, rows, bins) array: not traversable, traversable."""
    return np.bincount(cells, minlength=2 * rows * bins).reshape(2, rows, bins)


class RowHistogram:
    """Streaming within-row AUROC: positives and negatives counted per image row in
    ``bins`` equal score bins. It is the AUROC over (traversable, not traversable) pixel
    pairs that lie in the same row, pooled over frames and weighted by each row's pair
    count, so any score that depends on the row alone gets exactly 0.5: what a model knows
    of terrain beyond where drivable ground usually lies in the picture. Frames of another
    height are mapped onto the first frame's rows (or ``rows``) by their relative height.

    Pixels are counted in batches: a frame's cells wait until the waiting ones outnumber
    the histogram's counts, since one bincount per frame of a 192-row, 1000-bin histogram
    spent most of its time on its 384,000-count output, not on the frame's pixels."""

    def __init__(self, bins: int, rows: int = 0):
        if bins < 2:
            raise ValueError(f"a row histogram needs >= 2 bins, got {bins}")
        self.bins = bins
        self.rows = 0
        self._pos = self._neg = np.zeros((0, bins), dtype=np.int64)
        self._waiting: list[np.ndarray] = []
        self._waiting_cells = 0
        if rows:
            self._start(rows)

    def _start(self, rows: int) -> None:
        self.rows = rows
        self._pos = np.zeros((rows, self.bins), dtype=np.int64)
        self._neg = np.zeros((rows, self.bins), dtype=np.int64)

    def add(self, scores: np.ndarray, gt: np.ndarray) -> None:
        if not self.rows:
            self._start(np.shape(gt)[0])
        self.add_cells(row_cells(scores, gt, self.rows, self.bins))

    def add_cells(self, cells: np.ndarray) -> None:
        """Add ``row_cells`` made at this histogram's rows and bins."""
        if not self.rows:
            raise ValueError("a row histogram takes cells once its rows are known")
        self._waiting.append(cells)
        self._waiting_cells += cells.size
        if self._waiting_cells >= 2 * self.rows * self.bins:
            self._count()

    def _count(self) -> None:
        if self._waiting:
            neg, pos = cell_counts(np.concatenate(self._waiting), self.rows, self.bins)
            self._neg += neg
            self._pos += pos
            self._waiting, self._waiting_cells = [], 0

    @property
    def pos(self) -> np.ndarray:
        """Traversable pixels per (row, score bin)."""
        self._count()
        return self._pos

    @property
    def neg(self) -> np.ndarray:
        """Not traversable pixels per (row, score bin)."""
        self._count()
        return self._neg

    def add_counts(self, pos: np.ndarray, neg: np.ndarray) -> None:
        """Add (rows, bins) counts; negative ones take a frame out of a running window."""
        if not self.rows:
            self._start(pos.shape[0])
        if pos.shape != self._pos.shape:
            raise ValueError(f"cannot add row counts {pos.shape} to a histogram {self._pos.shape}")
        self._pos += pos
        self._neg += neg

    def merge(self, other: RowHistogram) -> None:
        if other.bins != self.bins:
            raise ValueError(f"cannot merge row histograms of {other.bins} and {self.bins} bins")
        if other.rows:
            self.add_counts(other.pos, other.neg)

    @property
    def pairs(self) -> float:
        """(traversable, not traversable) pixel pairs that share a row (a float: the count
        grows with the square of the frames and would overflow int64 on a long stream)."""
        return float((self.pos.sum(axis=1).astype(np.float64) * self.neg.sum(axis=1)).sum())

    def auroc(self) -> float | None:
        """The within-row AUROC (ties count half), or None while no row holds both classes."""
        return grouped_auroc(self.pos, self.neg)


ROW_ONLY_WITHIN_ROW = 0.5
"""The within-row AUROC of any score that depends on the row alone: every pair is a tie."""


def row_prior_within_row(hist: RowHistogram) -> float | None:
    """The row prior's within-row AUROC on the pixels ``hist`` counted, wherever they hold a
    pair (no second histogram of the prior)."""
    return ROW_ONLY_WITHIN_ROW if hist.pairs else None


def rank_u(positive: np.ndarray, negative: np.ndarray) -> float:
    """Mann-Whitney U of positives over negatives (ties count half), from joint ranks."""
    joint = np.concatenate([positive, negative])
    order = np.argsort(joint, kind="mergesort")
    ranks = np.empty(len(joint))
    ranks[order] = np.arange(1, len(joint) + 1)
    sorted_scores = joint[order]  # ties share the mean of their ranks
    starts = np.r_[0, np.flatnonzero(np.diff(sorted_scores)) + 1]
    ends = np.r_[starts[1:], len(joint)]
    mean_rank = (starts + ends + 1) / 2.0
    ranks[order] = np.repeat(mean_rank, ends - starts)
    return float(ranks[: len(positive)].sum() - len(positive) * (len(positive) + 1) / 2.0)


def pair_auroc(
    scores: np.ndarray, labels: np.ndarray, positive: int = 1, negative: int = 0
) -> dict[str, float | None]:
    """Exact AUROC of cells coded ``positive`` against those coded ``negative`` (other codes
    ignored) on B x h x w arrays: pooled, and within rows (pairs of one row of one frame,
    pooled over rows, as ``RowHistogram``). None where a figure has no pair. With PU codes
    (labeled positive against unlabeled) it is the PU AUROC, which, for labels drawn at
    random among the traversable cells, rises and falls with the true AUROC."""
    scores, labels = np.asarray(scores, np.float64), np.asarray(labels)
    is_pos, is_neg = labels == positive, labels == negative
    pooled = None
    if is_pos.any() and is_neg.any():
        pooled = rank_u(scores[is_pos], scores[is_neg]) / float(is_pos.sum() * is_neg.sum())
    u = pairs = 0.0
    for s, p, n in zip(
        scores.reshape(-1, scores.shape[-1]),
        is_pos.reshape(-1, scores.shape[-1]),
        is_neg.reshape(-1, scores.shape[-1]),
        strict=True,
    ):
        if p.any() and n.any():
            u += rank_u(s[p], s[n])
            pairs += float(p.sum()) * float(n.sum())
    return {"auroc": pooled, "within_row_auroc": u / pairs if pairs else None}
