"""Prequential evaluation of online learning: every frame is scored before its own label
can have been trained on, and the scores are compared with ground truth as they come.

Metrics are kept per condition segment (a new segment starts whenever the condition
changes), for the last ``tail`` frames of each segment, and as a running window inside the
segment, all beside the row prior on the same pixels. Memory is bounded: per-frame
histograms live only in the window and tail queues.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from online_trav.config import Config
from online_trav.eval.metrics import (
    ScoreHistogram,
    binned_counts,
    row_prior_counts,
    valid_pixels,
)

SUMMARY_KEYS = ("auroc", "maxf", "ap")


def _metrics(hist: ScoreHistogram) -> dict[str, float] | None:
    """auroc, maxf, ap of a histogram, or None while it lacks one of the classes."""
    if hist.pos.sum() == 0 or hist.neg.sum() == 0:
        return None
    full = hist.metrics()
    return {k: round(full[k], 4) for k in SUMMARY_KEYS}


def _merged(hists, bins: int) -> ScoreHistogram:
    total = ScoreHistogram(bins)
    for h in hists:
        total.merge(h)
    return total


@dataclass
class Segment:
    condition: str
    start: int
    bins: int
    window_bins: int
    window: int
    tail: int
    end: int = 0
    frames: int = 0
    best_tail_auroc: float | None = None  # best AUROC of any full tail-length window
    model: ScoreHistogram = None
    prior: ScoreHistogram = None
    recent: deque = field(default_factory=deque)

    def __post_init__(self) -> None:
        self.model, self.prior = ScoreHistogram(self.bins), ScoreHistogram(self.bins)
        self.recent = deque(maxlen=max(self.window, self.tail))


class Prequential:
    def __init__(self, config: Config) -> None:
        online = config.online
        self.bins = config.evaluation.bins
        self.window_bins = online.eval_window_bins
        self.window = online.eval_window
        self.tail = online.eval_tail
        self.recovery_auroc = online.recovery_auroc
        self.recovery_margin = online.recovery_margin
        self.segments: list[Segment] = []
        self.overall = (ScoreHistogram(self.bins), ScoreHistogram(self.bins))
        self.series: list[dict] = []

    def add(
        self, index: int, condition: str | None, score: np.ndarray, gt: np.ndarray, version: int
    ) -> None:
        condition = condition or "all"
        if not self.segments or self.segments[-1].condition != condition:
            self.segments.append(
                Segment(condition, index, self.bins, self.window_bins, self.window, self.tail)
            )
        seg = self.segments[-1]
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
        seg.recent.append(small)
        seg.frames += 1
        seg.end = index
        recent = list(seg.recent)
        if len(recent) >= self.tail:  # a stable segment ends near its best window
            tail = _metrics(_merged((w[0] for w in recent[-self.tail :]), self.window_bins))
            if tail and (seg.best_tail_auroc is None or tail["auroc"] > seg.best_tail_auroc):
                seg.best_tail_auroc = tail["auroc"]
        window = recent[-self.window :]
        run = _metrics(_merged((w[0] for w in window), self.window_bins))
        run_prior = _metrics(_merged((w[1] for w in window), self.window_bins))
        self.series.append(
            {
                "frame": index,
                "condition": condition,
                "version": version,
                "auroc": run and run["auroc"],
                "reference_auroc": run_prior and run_prior["auroc"],
                "window_frames": len(window),
            }
        )

    def _recovery(self, seg: Segment, target: float | None) -> int | None:
        """Frames from the segment's start until the running AUROC over a full window of
        the new condition first reaches ``target`` (a part-filled window lets a few lucky
        frames decide it), or None if it never does."""
        if target is None:
            return None
        for row in self.series:
            if (
                row["condition"] == seg.condition
                and seg.start <= row["frame"] <= seg.end
                and row["window_frames"] >= self.window
                and (row["auroc"] or 0) >= target
            ):
                return row["frame"] - seg.start
        return None

    def summary(self) -> dict:
        segments = []
        for seg in self.segments:
            tail = list(seg.recent)[-self.tail :]
            tail_metrics = _metrics(_merged((w[0] for w in tail), self.window_bins)) or {}
            tail_level = tail_metrics.get("auroc")
            if tail_level is not None:
                tail_level -= self.recovery_margin
            segments.append(
                {
                    "condition": seg.condition,
                    "start": seg.start,
                    "end": seg.end,
                    "frames": seg.frames,
                    **(_metrics(seg.model) or {}),
                    "reference": _metrics(seg.prior),
                    "tail": {
                        "frames": len(tail),
                        **tail_metrics,
                        "reference": _metrics(_merged((w[1] for w in tail), self.window_bins)),
                    },
                    "best_tail_auroc": seg.best_tail_auroc,
                    "recovery_frames": self._recovery(seg, self.recovery_auroc),
                    "recovery_to_tail_frames": self._recovery(seg, tail_level),
                }
            )
        return {
            "overall": {
                **(_metrics(self.overall[0]) or {}),
                "reference": _metrics(self.overall[1]),
            },
            "segments": segments,
            "recovery_auroc": self.recovery_auroc,
        }

    def plot(
        self, path: Path, title: str = "prequential AUROC", training_start: int | None = None
    ) -> None:
        """Write ``figure`` as a PNG."""
        import matplotlib.pyplot as plt

        fig = self.figure(title, training_start)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=100)
        plt.close(fig)

    def figure(self, title: str = "prequential AUROC", training_start: int | None = None):
        """Running AUROC over frames, the row prior dashed, the recovery target and where
        training starts labelled, condition changes marked. ``training_start`` is the first
        frame the trainer stepped on; without it the plot marks the first frame scored with
        trained weights (a model version above the first frame's), which is where training
        starts to show."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        frames = [r["frame"] for r in self.series]
        fig, ax = plt.subplots(figsize=(10, 4))
        ax.plot(frames, [r["auroc"] for r in self.series], label="online model")
        ax.plot(frames, [r["reference_auroc"] for r in self.series], "--", label="row prior")
        ax.axhline(
            self.recovery_auroc,
            color="grey",
            lw=0.8,
            ls=":",
            label=f"recovery target (AUROC {self.recovery_auroc:g})",
        )
        start, what = training_start, "training starts"
        if start is None:
            start, what = self._first_trained_frame(), "first trained weights"
        if start is not None:
            ax.axvline(start, color="tab:green", lw=1.2, ls="--", label=f"{what} (frame {start})")
        for seg in self.segments:
            ax.axvline(seg.start, color="k", lw=0.8)
            ax.text(seg.start, 1.0, f" {seg.condition}", va="top", fontsize=9)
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
