"""Evaluate a trained model on frames with ground truth, next to the row prior.

Both are accumulated in streaming score histograms over the same pixels (gt != 255), overall
and per ``frame.condition``, so memory stays constant however long the sequence is; per-row
histograms beside them give the within-row AUROC (the row prior's is 0.5).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from online_trav.config import Config
from online_trav.eval.metrics import RowHistogram, ScoreHistogram, row_prior
from online_trav.frames import Frame
from online_trav.learning.checkpoint import load_model

OVERALL = "all"
REFERENCE = "reference_model"


class Accumulator:
    """Histograms of one scorer, overall and per condition: scores, and scores per row."""

    def __init__(self, bins: int, row_bins: int):
        self.bins, self.row_bins = bins, row_bins
        self.groups: dict[str, tuple[ScoreHistogram, RowHistogram]] = {}

    def add(self, condition: str | None, scores, gt) -> None:
        for key in {OVERALL, condition or OVERALL}:
            if key not in self.groups:
                self.groups[key] = ScoreHistogram(self.bins), RowHistogram(self.row_bins)
            for hist in self.groups[key]:
                hist.add(scores, gt)

    def metrics(self, key: str) -> dict:
        hist, rows = self.groups[key]
        metrics = hist.metrics()  # the within-row AUROC printed beside the AUROC
        auroc = {"auroc": metrics.pop("auroc"), "within_row_auroc": rows.auroc()}
        return {**auroc, **metrics, "pixels": hist.pixels}


def evaluate_model(
    checkpoint: str | Path,
    frames: Iterable[Frame],
    config: Config,
    reference: str | Path | None = None,
) -> dict:
    """Metrics of the checkpoint's model on ``frames`` (those without gt_mask are skipped).

    Returns auroc, within_row_auroc, maxf, ap, pre, rec, fpr, fnr, threshold (overall),
    ``reference`` (the same for the row prior, whose within_row_auroc is 0.5), ``conditions``
    {name: {..., reference}} when frames carry conditions, and the frame counts. A
    ``reference`` checkpoint (the supervised upper bound, say) is scored on the same pixels
    and reported as ``reference_model`` at each level.
    """
    if reference is None:
        return evaluate_models({"model": checkpoint}, frames, config)["model"]
    both = evaluate_models({"model": checkpoint, REFERENCE: reference}, frames, config)
    result, bound = both["model"], both[REFERENCE]
    result[REFERENCE] = _without_prior(bound) | {"checkpoint": str(reference)}
    for name, metrics in result.get("conditions", {}).items():
        metrics[REFERENCE] = _without_prior(bound["conditions"][name])
    return result


def _without_prior(metrics: dict) -> dict:
    skip = ("reference", "conditions", "frames", "frames_without_gt", "checkpoint")
    return {k: v for k, v in metrics.items() if k not in skip}


def evaluate_models(
    checkpoints: dict[str, str | Path], frames: Iterable[Frame], config: Config
) -> dict[str, dict]:
    """``evaluate_model`` for several checkpoints in one pass over the frames (a source is
    read, or a synthetic world rendered, once for all of them); keyed like ``checkpoints``."""
    models = {name: load_model(path)[0] for name, path in checkpoints.items()}
    bins = config.evaluation.bins, config.evaluation.row_bins
    ours = {name: Accumulator(*bins) for name in models}
    prior = Accumulator(*bins)
    used = skipped = 0
    for frame in frames:
        if frame.gt_mask is None or frame.image is None:
            skipped += 1
            continue
        for name, model in models.items():
            ours[name].add(frame.condition, model.score(frame.image)[0].numpy(), frame.gt_mask)
        prior.add(frame.condition, row_prior(*frame.gt_mask.shape), frame.gt_mask)
        used += 1
    if not used:
        raise ValueError("evaluation needs frames with ground truth; none of the frames has one")
    return {
        name: _result(ours[name], prior, checkpoints[name], used, skipped) for name in models
    }


def _result(ours: Accumulator, prior: Accumulator, checkpoint, used: int, skipped: int) -> dict:
    result = {**ours.metrics(OVERALL), "reference": prior.metrics(OVERALL)}
    conditions = sorted(k for k in ours.groups if k != OVERALL)
    if conditions:
        result["conditions"] = {
            c: {**ours.metrics(c), "reference": prior.metrics(c)} for c in conditions
        }
    result.update(frames=used, frames_without_gt=skipped, checkpoint=str(checkpoint))
    return result
