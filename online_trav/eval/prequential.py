"""Prequential evaluation of online learning: every frame is scored before its own label
can have been trained on, and the scores are compared with ground truth as they come.

Metrics are kept per condition segment (a new segment starts whenever the condition
changes), for the last ``tail`` frames of each segment, and as a running window inside the
segment, all beside the row prior on the same pixels, each with its within-row AUROC and
its position-free AUROC (exact, on a lattice of sampled pixels, ``prequential_locations``;
the row prior's is 0.5 there too). Memory is bounded: per-frame histograms live only in the
window and tail queues (the within-row ones in coarse bins, kept as running sums), and the
position-free figures keep the current segment's last frames' sampled pixels.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from online_trav.config import Config
from online_trav.eval.metrics import (
    RowHistogram,
    ScoreHistogram,
    binned_counts,
    cell_counts,
    row_cells,
    row_prior_counts,
    row_prior_within_row,
    valid_pixels,
)
from online_trav.eval.position_free import POSITION_ONLY
from online_trav.eval.prequential_figure import draw_curves, draw_marks
from online_trav.eval.prequential_locations import LocationPairs, LocationSampler

SUMMARY_KEYS = ("auroc", "maxf", "ap")
DIGITS = 4
"""Decimals of the figures in the summary and the series."""


def _rounded(value: float | None) -> float | None:
    return None if value is None else round(value, DIGITS)


def _metrics(hist: ScoreHistogram) -> dict[str, float] | None:
    """auroc, maxf, ap of a histogram, or None while it lacks one of the classes."""
    if hist.pos.sum() == 0 or hist.neg.sum() == 0:
        return None
    full = hist.metrics()
    return {k: _rounded(full[k]) for k in SUMMARY_KEYS}


def _figures(
    hist: ScoreHistogram, within_row: float | None, position_free: float | None
) -> dict | None:
    """``_metrics`` and the within-row and position-free AUROC of the same pixels, or None."""
    found = _metrics(hist)
    return found and {
        **found,
        "within_row_auroc": _rounded(within_row),
        "position_free_auroc": _rounded(position_free),
    }


def _position_only(model_figure: float | None) -> float | None:
    """The position-free AUROC of a score of position alone (the row prior) on the pixels a
    model's figure came from: 0.5 wherever the model's has a pair."""
    return None if model_figure is None else POSITION_ONLY


def _best(best: float | None, value: float | None) -> float | None:
    """The higher of a best figure so far and a new one (None: not yet measured)."""
    if value is None or (best is not None and best >= value):
        return best
    return value


def _less_margin(value: float | None, margin: float) -> float | None:
    return None if value is None else value - margin


class CountWindow:
    """The counts of the last ``frames`` frames, summed into ``total`` (a ``RowHistogram`` or
    a ``ScoreHistogram``): a frame's (negatives, positives) are added when it comes and
    subtracted when it leaves, so a frame costs two small sums however long the window
    (merging the queue each frame would cost the window's length)."""

    def __init__(self, frames: int, total: RowHistogram | ScoreHistogram) -> None:
        self.frames = frames
        self.queue: deque[tuple[np.ndarray, np.ndarray] | np.ndarray] = deque()
        self.total = total

    def push(self, counts: tuple[np.ndarray, np.ndarray] | np.ndarray) -> None:
        """A frame's (negatives, positives): ``cell_counts``, or a histogram's pair."""
        self.queue.append(counts)
        self.total.add_counts(counts[1], counts[0])
        if len(self.queue) > self.frames:
            neg, pos = self.queue.popleft()
            self.total.add_counts(-pos, -neg)


WINDOW, TAIL, RECENT = range(3)
"""The position-free windows of a segment: the running one, the tail, the recovery one."""


@dataclass
class Segment:
    """One condition's run of frames: its histograms, and the running window and tail of
    its coarse score counts and of its within-row and position-free counts."""

    condition: str
    start: int
    model: ScoreHistogram
    prior: ScoreHistogram
    rows: RowHistogram
    row_window: CountWindow
    row_tail: CountWindow
    row_recent: CountWindow  # the short window that recovery is measured on
    score_window: tuple[CountWindow, CountWindow]  # the model's and the row prior's
    score_tail: tuple[CountWindow, CountWindow]  # the longer of the two is what a state keeps
    locations: LocationPairs  # its windows: WINDOW, TAIL and RECENT
    end: int = 0
    frames: int = 0
    best_tail_auroc: float | None = None  # best AUROC of any full tail-length window
    best_tail_within_row_auroc: float | None = None  # and best within-row AUROC
    best_tail_position_free_auroc: float | None = None  # and best position-free AUROC

    def add_scores(self, pair: tuple[ScoreHistogram, ScoreHistogram]) -> None:
        """A frame's coarse histograms (model, row prior) into the running sums of the
        window and the tail (merging the window's frames each frame took a millisecond)."""
        for windows in (self.score_window, self.score_tail):
            for window, hist in zip(windows, pair, strict=True):
                window.push((hist.neg, hist.pos))

    def add_rows(self, cells: np.ndarray, coarse: np.ndarray) -> None:
        """A frame's within-row cells for the segment, and its coarse counts (int32: one
        frame's fit) for the running window and the tail, which share them."""
        self.rows.add_cells(cells)
        coarse = coarse.astype(np.int32)
        for window in self.row_windows:
            window.push(coarse)

    @property
    def row_windows(self) -> tuple[CountWindow, ...]:
        return self.row_window, self.row_tail, self.row_recent


class Prequential:
    def __init__(self, config: Config) -> None:
        online = config.online
        self.bins = config.evaluation.bins
        self.window_bins = online.eval_window_bins
        self.row_bins = config.evaluation.row_bins
        self.window_row_bins = online.eval_window_row_bins
        self.window = online.eval_window
        self.tail = online.eval_tail
        self.recovery_auroc = online.recovery_auroc
        self.recovery_margin = online.recovery_margin
        self.recovery_window = online.recovery_window
        self.sampler = LocationSampler(online.eval_location_grid)
        self.segments: list[Segment] = []
        self.overall = (ScoreHistogram(self.bins), ScoreHistogram(self.bins))
        self.rows = 0  # image rows of the within-row counts: the first frame's
        self.series: list[dict] = []

    def _segment(self, condition: str, start: int) -> Segment:
        return Segment(
            condition,
            start,
            model=ScoreHistogram(self.bins),
            prior=ScoreHistogram(self.bins),
            rows=RowHistogram(self.row_bins, self.rows),
            row_window=self._row_window(self.window),
            row_tail=self._row_window(self.tail),
            row_recent=self._row_window(self.recovery_window),
            score_window=(self._score_window(self.window), self._score_window(self.window)),
            score_tail=(self._score_window(self.tail), self._score_window(self.tail)),
            locations=LocationPairs(
                (self.window, self.tail, self.recovery_window), self.sampler.locations
            ),
        )

    def _row_window(self, frames: int) -> CountWindow:
        return CountWindow(frames, RowHistogram(self.window_row_bins))

    def _score_window(self, frames: int) -> CountWindow:
        return CountWindow(frames, ScoreHistogram(self.window_bins))

    def add(
        self, index: int, condition: str | None, score: np.ndarray, gt: np.ndarray, version: int
    ) -> None:
        condition = condition or "all"
        self.rows = self.rows or gt.shape[0]
        if not self.segments or self.segments[-1].condition != condition:
            if self.segments:
                self.segments[-1].locations.close()
            self.segments.append(self._segment(condition, index))
        seg = self.segments[-1]
        self._add_scores(seg, score, gt)
        self._add_within_row(seg, score, gt)
        seg.locations.push(*self.sampler.sample(score, gt))
        seg.frames += 1
        seg.end = index
        if len(seg.score_tail[0].queue) >= self.tail:  # a full tail: a stable segment ends
            self._best_tail(seg)  # near its best window
        self.series.append(self._series_row(index, condition, version, seg))

    def _add_scores(self, seg: Segment, score: np.ndarray, gt: np.ndarray) -> None:
        """The frame's score and row-prior counts into the segment's and the overall fine
        histograms, and as a coarse pair into the segment's window and tail."""
        small = ScoreHistogram(self.window_bins), ScoreHistogram(self.window_bins)
        # each score map is binned once per histogram size, not once per histogram: six
        # masked passes over a 512 x 192 frame took 50 to 100 ms of the foreground; the row
        # prior is binned by rows (15 against 9 ms a frame for the whole of add)
        pixels = valid_pixels(score, gt)
        for count, fine, window in (
            (lambda bins: binned_counts(*pixels, bins), (seg.model, self.overall[0]), small[0]),
            (lambda bins: row_prior_counts(gt, bins), (seg.prior, self.overall[1]), small[1]),
        ):
            counts = count(self.bins)
            for hist in fine:
                hist.add_counts(*counts)
            if self.bins % self.window_bins == 0:  # coarse bins are sums of fine ones
                ratio = self.bins // self.window_bins
                window.add_counts(*(c.reshape(-1, ratio).sum(axis=1) for c in counts))
            else:
                window.add_counts(*count(self.window_bins))
        seg.add_scores(small)

    def _add_within_row(self, seg: Segment, score: np.ndarray, gt: np.ndarray) -> None:
        """Within-row: fine cells for the segment, coarse counts for its window and tail."""
        cells = row_cells(score, gt, self.rows, self.row_bins)
        if self.row_bins % self.window_row_bins == 0:  # coarse cells of the fine ones
            coarse = cells // (self.row_bins // self.window_row_bins)
        else:
            coarse = row_cells(score, gt, self.rows, self.window_row_bins)
        seg.add_rows(cells, cell_counts(coarse, self.rows, self.window_row_bins))

    def _best_tail(self, seg: Segment) -> None:
        """Raise the segment's best tail AUROC, within-row and position-free AUROC to the
        last full tail's."""
        tail = _metrics(seg.score_tail[0].total)
        seg.best_tail_auroc = _best(seg.best_tail_auroc, tail and tail["auroc"])
        seg.best_tail_within_row_auroc = _best(
            seg.best_tail_within_row_auroc, seg.row_tail.total.auroc()
        )
        seg.best_tail_position_free_auroc = _best(
            seg.best_tail_position_free_auroc, seg.locations.auroc(TAIL)
        )

    def _series_row(self, index: int, condition: str, version: int, seg: Segment) -> dict:
        """The series row of frame ``index``: the running figures over the last window."""
        model, prior = seg.score_window
        run, run_prior = _metrics(model.total), _metrics(prior.total)
        return {
            "frame": index,
            "condition": condition,
            "version": version,
            "auroc": run and run["auroc"],
            "within_row_auroc": _rounded(seg.row_window.total.auroc()),
            "position_free_auroc": _rounded(seg.locations.auroc(WINDOW)),
            "recent_within_row_auroc": self._recent(
                len(seg.row_recent.queue), seg.row_recent.total.auroc
            ),
            "recent_position_free_auroc": self._recent(
                seg.locations.filled(RECENT), lambda: seg.locations.auroc(RECENT)
            ),
            "reference_auroc": run_prior and run_prior["auroc"],
            "window_frames": len(model.queue),
        }

    def _recent(self, frames: int, auroc: Callable[[], float | None]) -> float | None:
        """The ``auroc`` of the short window that recovery is measured on, holding ``frames``,
        once it is full (a resumed run's position-free one refills after a state saved
        without its counts)."""
        return _rounded(auroc()) if frames >= self.recovery_window else None

    def latest(self, index: int) -> dict | None:
        """The series row of frame ``index`` if it is the last frame added, else None (a
        frame without ground truth or not scored adds none)."""
        if self.series and self.series[-1]["frame"] == index:
            return self.series[-1]
        return None

    def _recovery(
        self, seg: Segment, target: float | None, figure: str = "auroc"
    ) -> int | None:
        """Frames from the segment's start until the running ``figure`` over a full window
        of the new condition first reaches ``target`` (a part-filled window lets a few lucky
        frames decide it), or None if it never does. ``recent_within_row_auroc`` is full
        once it has a value."""
        if target is None:
            return None
        for row in self.series:
            full = figure != "auroc" or row["window_frames"] >= self.window
            if (
                row["condition"] == seg.condition
                and seg.start <= row["frame"] <= seg.end
                and full
                and (row.get(figure) or 0) >= target
            ):
                return row["frame"] - seg.start
        return None

    def summary(self) -> dict:
        rows = RowHistogram(self.row_bins)  # the segments' sums: one addition less a frame
        for seg in self.segments:
            rows.merge(seg.rows)
        concordant, pairs = sum((seg.locations.segment for seg in self.segments), np.zeros(2))
        position_free = float(concordant / pairs) if pairs else None
        return {
            "overall": {
                **(_figures(self.overall[0], rows.auroc(), position_free) or {}),
                "reference": _figures(
                    self.overall[1], row_prior_within_row(rows), _position_only(position_free)
                ),
            },
            "segments": [self._segment_summary(seg) for seg in self.segments],
            "recovery_auroc": self.recovery_auroc,
        }

    def _segment_summary(self, seg: Segment) -> dict:
        """A segment's figures, its tail's, its best tail and its recovery frames."""
        tail = self._tail_summary(seg)
        margin = self.recovery_margin
        position_free = seg.locations.auroc()
        return {
            "condition": seg.condition,
            "start": seg.start,
            "end": seg.end,
            "frames": seg.frames,
            **(_figures(seg.model, seg.rows.auroc(), position_free) or {}),
            "reference": _figures(
                seg.prior, row_prior_within_row(seg.rows), _position_only(position_free)
            ),
            "tail": tail,
            "best_tail_auroc": seg.best_tail_auroc,
            "best_tail_within_row_auroc": _rounded(seg.best_tail_within_row_auroc),
            "best_tail_position_free_auroc": _rounded(seg.best_tail_position_free_auroc),
            "recovery_frames": self._recovery(seg, self.recovery_auroc),
            "recovery_to_tail_frames": self._recovery(
                seg, _less_margin(tail.get("auroc"), margin)
            ),
            # the within-row (position-free) AUROC of the last recovery_window frames back
            # at the tail's, less the margin
            "recovery_within_row_frames": self._recovery(
                seg,
                _less_margin(tail.get("within_row_auroc"), margin),
                "recent_within_row_auroc",
            ),
            "recovery_position_free_frames": self._recovery(
                seg,
                _less_margin(tail.get("position_free_auroc"), margin),
                "recent_position_free_auroc",
            ),
        }

    def _tail_summary(self, seg: Segment) -> dict:
        """The figures of the segment's last ``tail`` frames, beside the row prior's."""
        model, prior = seg.score_tail
        position_free = seg.locations.auroc(TAIL)
        return {
            "frames": len(model.queue),
            **(_figures(model.total, seg.row_tail.total.auroc(), position_free) or {}),
            "reference": _figures(
                prior.total,
                row_prior_within_row(seg.row_tail.total),
                _position_only(position_free),
            ),
        }

    def plot(
        self,
        path: Path,
        title: str = "prequential AUROC",
        training_start: int | None = None,
        rejected: list[int] | None = None,
    ) -> None:
        """Write ``figure`` as a PNG."""
        import matplotlib.pyplot as plt

        fig = self.figure(title, training_start, rejected)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=100)
        plt.close(fig)

    def figure(
        self,
        title: str = "prequential AUROC",
        training_start: int | None = None,
        rejected: list[int] | None = None,
    ):
        """Running AUROC over frames, its within-row AUROC dotted, its position-free AUROC
        dash-dot, the row prior dashed (its within-row and position-free AUROC are 0.5,
        thin lines), the recovery target and where training starts
        labelled, condition changes marked, and a tick at the foot for each update the
        publishing guard rejected (``rejected``: the frames at which it did).
        ``training_start`` is the first frame the trainer stepped on; without it the plot
        marks the first frame scored with trained weights (a model version above the first
        frame's), which is where training starts to show."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(10, 4))
        draw_curves(ax, self.series, self.recovery_auroc)
        start, what = training_start, "training starts"
        if start is None:
            start, what = self._first_trained_frame(), "first trained weights"
        conditions = [(seg.start, seg.condition) for seg in self.segments]
        draw_marks(ax, start, what, rejected, conditions)
        ax.set(
            xlabel="frame",
            ylabel=f"AUROC (running, {self.window} frames)",
            ylim=(0.3, 1.02),
            title=title,
        )
        ax.legend(loc="lower right")
        fig.tight_layout()
        return fig

    def _first_trained_frame(self) -> int | None:
        """The first frame scored with a newer model version than the first frame's."""
        if not self.series or self.series[0]["version"] is None:
            return None
        first = self.series[0]["version"]
        later = (r["frame"] for r in self.series if (r["version"] or first) > first)
        return next(later, None)
