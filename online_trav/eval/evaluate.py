"""Evaluate a trained model on frames with ground truth, next to three position priors.

Scores are accumulated in streaming histograms over the same pixels (gt != 255), overall
and per ``frame.condition``, so memory stays bounded however long the sequence is: score
bins give the AUROC and the rest, per-row bins the within-row AUROC, per-location bins the
position-free AUROC. The references are scores of position alone: the row prior, the 2-D
position prior P(traversable | pixel) fitted on the evaluated frames, and the
label-position prior (how often each pixel is a positive in the labels the model learned
from); each scores 0.5 on the position-free figure, and a model that does not beat all
three has learned nothing an image is needed for.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from online_trav.config import Config
from online_trav.eval.metrics import RowHistogram, ScoreHistogram, row_prior
from online_trav.eval.position_free import (
    POSITION_ONLY,
    LocationHistogram,
    fixed_map_figures,
    label_frequency,
    position_prior,
)
from online_trav.frames import Frame
from online_trav.learning.checkpoint import load_model

OVERALL = "all"
REFERENCE = "reference_model"
POSITION_PRIOR = "position_prior"
LABEL_PRIOR = "label_position_prior"


class Accumulator:
    """Histograms of one scorer, overall and per condition: scores, scores per row and,
    unless ``location_bins`` is 0, scores per pixel location."""

    def __init__(self, bins: int, row_bins: int, location_bins: int = 0):
        self.bins, self.row_bins, self.location_bins = bins, row_bins, location_bins
        self.groups: dict[str, tuple] = {}

    def add(self, condition: str | None, scores, gt) -> None:
        for key in {OVERALL, condition or OVERALL}:
            if key not in self.groups:
                hists = [ScoreHistogram(self.bins), RowHistogram(self.row_bins)]
                if self.location_bins:
                    hists.append(LocationHistogram(self.location_bins))
                self.groups[key] = tuple(hists)
            for hist in self.groups[key]:
                hist.add(scores, gt)

    def locations(self, key: str) -> LocationHistogram | None:
        return self.groups[key][2] if self.location_bins else None

    def metrics(self, key: str) -> dict:
        hist, rows = self.groups[key][:2]
        metrics = hist.metrics()  # the within-row AUROC printed beside the AUROC
        where = self.locations(key)
        auroc = {
            "auroc": metrics.pop("auroc"),
            "within_row_auroc": rows.auroc(),
            "position_free_auroc": where.auroc() if where is not None else None,
        }
        return {**auroc, **metrics, "pixels": hist.pixels}


def evaluate_model(
    checkpoint: str | Path,
    frames: Iterable[Frame],
    config: Config,
    reference: str | Path | None = None,
    label_masks: Iterable[np.ndarray] | None = None,
) -> dict:
    """Metrics of the checkpoint's model on ``frames`` (those without gt_mask are skipped).

    Returns auroc, within_row_auroc, position_free_auroc, maxf, ap, pre, rec, fpr, fnr,
    threshold (overall), ``reference`` (the same for the row prior, whose within-row and
    position-free figures are 0.5), ``position_prior`` (the 2-D prior fitted on these
    frames), ``label_position_prior`` where ``label_masks`` (the PU labels the model learned
    from) are given, ``conditions`` {name: {...}} when frames carry conditions, and the
    frame counts. A ``reference`` checkpoint (the supervised upper bound, say) is scored on
    the same pixels and reported as ``reference_model`` at each level.
    """
    if reference is None:
        return evaluate_models({"model": checkpoint}, frames, config, label_masks)["model"]
    both = evaluate_models(
        {"model": checkpoint, REFERENCE: reference}, frames, config, label_masks
    )
    result, bound = both["model"], both[REFERENCE]
    result[REFERENCE] = _without_prior(bound) | {"checkpoint": str(reference)}
    for name, metrics in result.get("conditions", {}).items():
        metrics[REFERENCE] = _without_prior(bound["conditions"][name])
    return result


def _without_prior(metrics: dict) -> dict:
    skip = ("reference", POSITION_PRIOR, LABEL_PRIOR, "conditions", "frames",
            "frames_without_gt", "checkpoint")
    return {k: v for k, v in metrics.items() if k not in skip}


def evaluate_models(
    checkpoints: dict[str, str | Path],
    frames: Iterable[Frame],
    config: Config,
    label_masks: Iterable[np.ndarray] | None = None,
) -> dict[str, dict]:
    """``evaluate_model`` for several checkpoints in one pass over the frames (a source is
    read, or a synthetic world rendered, once for all of them); keyed like ``checkpoints``."""
    models = {name: load_model(path)[0] for name, path in checkpoints.items()}
    bins = config.evaluation.bins, config.evaluation.row_bins
    ours = {name: Accumulator(*bins, config.evaluation.location_bins) for name in models}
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
    first = next(iter(ours.values()))
    grid = first.locations(OVERALL).grid if first.location_bins else None
    label_map = label_frequency(label_masks, grid) if label_masks is not None and grid else None
    return {
        name: _result(ours[name], prior, label_map, checkpoints[name], used, skipped)
        for name in models
    }


def _references(ours: Accumulator, prior: Accumulator, label_map, key: str) -> dict:
    """The row prior, and the 2-D and label-position priors on the same pixels: exact, from
    the per-location pixel totals (each scores a location the same in every frame)."""
    refs = {"reference": {**prior.metrics(key), "position_free_auroc": POSITION_ONLY}}
    where = ours.locations(key)
    if where is None:
        return refs
    pos, neg = where.totals()
    refs[POSITION_PRIOR] = fixed_map_figures(position_prior(pos, neg), pos, neg)
    if label_map is not None:
        refs[LABEL_PRIOR] = fixed_map_figures(label_map, pos, neg)
    return refs


def _result(
    ours: Accumulator, prior: Accumulator, label_map, checkpoint, used: int, skipped: int
) -> dict:
    result = {**ours.metrics(OVERALL), **_references(ours, prior, label_map, OVERALL)}
    conditions = sorted(k for k in ours.groups if k != OVERALL)
    if conditions:
        result["conditions"] = {
            c: {**ours.metrics(c), **_references(ours, prior, label_map, c)} for c in conditions
        }
    result.update(frames=used, frames_without_gt=skipped, checkpoint=str(checkpoint))
    return result
