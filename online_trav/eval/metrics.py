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


def _from_counts(tp: np.ndarray, fp: np.ndarray, thresholds: np.ndarray) -> dict[str, float]:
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


def exact_metrics(scores: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    """All metrics from every pixel's score (memory grows with the pixel count)."""
    s, y = valid_pixels(scores, gt)
    order = np.argsort(-s, kind="mergesort")
    s, y = s[order], y[order]
    last_of_tie = np.r_[np.flatnonzero(np.diff(s)), s.size - 1]
    tp = np.cumsum(y)[last_of_tie].astype(np.float64)
    fp = (last_of_tie + 1) - tp
    return _from_counts(tp, fp, s[last_of_tie])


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
        return _from_counts(tp, fp, edges)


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


class RowHistogram:
    """Streaming within-row AUROC: positives and negatives counted per image row in
    ``bins`` equal score bins. It is the AUROC over (traversable, not traversable) pixel
    pairs that lie in the same row, pooled over frames and weighted by each row's pair
    count, so any score that depends on the row alone gets exactly 0.5: what a model knows
    of terrain beyond where drivable ground usually lies in the picture. Frames of another
    height are mapped onto the first frame's rows by their relative height."""

    def __init__(self, bins: int):
        if bins < 2:
            raise ValueError(f"a row histogram needs >= 2 bins, got {bins}")
        self.bins = bins
        self.rows = 0
        self.pos = np.zeros((0, bins), dtype=np.int64)
        self.neg = np.zeros((0, bins), dtype=np.int64)

    def add(self, scores: np.ndarray, gt: np.ndarray) -> None:
        scores, gt = np.asarray(scores), np.asarray(gt)
        if scores.shape != gt.shape or scores.ndim != 2:
            raise ValueError(f"score shape {scores.shape} and ground truth {gt.shape} differ")
        h = gt.shape[0]
        if not self.rows:
            self.rows = h
            self.pos = np.zeros((h, self.bins), dtype=np.int64)
            self.neg = np.zeros((h, self.bins), dtype=np.int64)
        row = (np.arange(h) * self.rows) // h
        keep = gt != IGNORE
        cell = (row[:, None] * self.bins + score_bins(scores, self.bins))[keep]
        is_pos = (gt[keep] == 1).astype(np.int64)
        size = self.rows * self.bins
        counts = np.bincount(cell + size * is_pos, minlength=2 * size)
        self.neg += counts[:size].reshape(self.rows, self.bins)
        self.pos += counts[size:].reshape(self.rows, self.bins)

    def merge(self, other: RowHistogram) -> None:
        if other.bins != self.bins:
            raise ValueError(f"cannot merge row histograms of {other.bins} and {self.bins} bins")
        if not other.rows:
            return
        if not self.rows:
            self.rows, self.pos, self.neg = other.rows, other.pos.copy(), other.neg.copy()
            return
        if other.rows != self.rows:
            raise ValueError(f"cannot merge row histograms of {other.rows} and {self.rows} rows")
        self.pos += other.pos
        self.neg += other.neg

    @property
    def pairs(self) -> int:
        """(traversable, not traversable) pixel pairs that share a row."""
        return int((self.pos.sum(axis=1) * self.neg.sum(axis=1)).sum())

    def auroc(self) -> float | None:
        """The within-row AUROC (ties count half), or None while no row holds both classes."""
        pairs = self.pairs
        if pairs == 0:
            return None
        below = np.cumsum(self.neg, axis=1) - self.neg  # negatives in lower bins, per row
        concordant = (self.pos * (below + 0.5 * self.neg)).sum()
        return float(concordant / pairs)
