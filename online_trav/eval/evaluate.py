"""Evaluate a trained model on frames with ground truth, next to three position priors.

Scores are accumulated in streaming histograms over the same pixels (gt != 255), overall
and per ``frame.condition``, so memory stays bounded however long the sequence is: score
bins give the AUROC and the rest, per-row bins the within-row AUROC, per-location bins the
position-free AUROC. The references are scores of position alone: the row prior, the 2-D
position prior P(traversable | pixel) fitted on the evaluated frames, and the
label-position prior (how often each pixel is a positive in the labels the model learned
from); each scores 0.5 on the position-free figure, and a model that does not beat all
three has learned nothing an image is needed for. Where frames carry ``gt_hazards``, every
scorer also gets the hazard figure (``eval/hazards.py``): each hazard on the route against
the traversable ground around it, which no score of position alone can tell apart.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from online_trav.config import Config
from online_trav.eval.hazards import HazardFigures, ScoreOf, location_map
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
HAZARDS = "hazards"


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
    the same pixels and reported as ``reference_model`` at each level. Where frames carry
    ``gt_hazards``, each scorer at each level has ``hazards`` (``HazardFigures.figures``:
    hazard AUROC, flagged and missed shares at that scorer's MaxF threshold, counts).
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


def picked(metrics: dict, keys: Iterable[str]) -> dict:
    """A scorer's figures ``keys`` (None where it has none), and its ``hazards`` where the
    frames had any: what a table of several scorers shows of each."""
    figures = {k: metrics.get(k) for k in keys}
    if HAZARDS in metrics:
        figures[HAZARDS] = metrics[HAZARDS]
    return figures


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
    settings = config.evaluation
    bins = settings.bins, settings.row_bins
    ours = {name: Accumulator(*bins, settings.location_bins) for name in models}
    hazards = {
        name: HazardFigures(settings.hazard_min_pixels, settings.hazard_window) for name in models
    }
    prior = Accumulator(*bins)
    used = skipped = 0
    for frame in frames:
        if frame.gt_mask is None or frame.image is None:
            skipped += 1
            continue
        for name, model in models.items():
            scores = model.score(frame.image)[0].numpy()
            ours[name].add(frame.condition, scores, frame.gt_mask)
            if frame.gt_hazards is not None:
                hazards[name].add(
                    frame.condition, scores, frame.gt_mask, frame.gt_hazards, frame.sequence
                )
        prior.add(frame.condition, row_prior(*frame.gt_mask.shape), frame.gt_mask)
        used += 1
    if not used:
        raise ValueError("evaluation needs frames with ground truth; none of the frames has one")
    first = next(iter(ours.values()))
    grid = first.locations(OVERALL).grid if first.location_bins else None
    label_map = label_frequency(label_masks, grid) if label_masks is not None and grid else None
    return {
        name: _result(ours[name], prior, hazards[name], label_map, checkpoints[name], used,
                      skipped)
        for name in models
    }


def _references(
    ours: Accumulator, prior: Accumulator, hazards: HazardFigures, label_map, key: str
) -> dict:
    """The row prior, and the 2-D and label-position priors on the same pixels: exact, from
    the per-location pixel totals (each scores a location the same in every frame); where
    the frames carried hazards, each one's hazard figure at its own MaxF threshold."""
    refs = {"reference": {**prior.metrics(key), "position_free_auroc": POSITION_ONLY}}
    maps: dict[str, ScoreOf] = {"reference": lambda shape: row_prior(*shape)}
    where = ours.locations(key)
    if where is not None:
        pos, neg = where.totals()
        fitted = position_prior(pos, neg)
        refs[POSITION_PRIOR] = fixed_map_figures(fitted, pos, neg)
        maps[POSITION_PRIOR] = location_map(fitted)
        if label_map is not None:
            refs[LABEL_PRIOR] = fixed_map_figures(label_map, pos, neg)
            maps[LABEL_PRIOR] = location_map(label_map)
    condition = None if key == OVERALL else key
    if hazards.seen(condition):
        for name, score_of in maps.items():
            threshold = refs[name]["threshold"]
            refs[name][HAZARDS] = hazards.prior_figures(condition, score_of, threshold)
    return refs


def _level(
    ours: Accumulator, prior: Accumulator, hazards: HazardFigures, label_map, key: str
) -> dict:
    """Every scorer's figures at ``key`` (OVERALL or a condition)."""
    level = ours.metrics(key)
    condition = None if key == OVERALL else key
    if hazards.seen(condition):
        level[HAZARDS] = hazards.figures(condition, level["threshold"])
    return {**level, **_references(ours, prior, hazards, label_map, key)}


def _result(
    ours: Accumulator,
    prior: Accumulator,
    hazards: HazardFigures,
    label_map,
    checkpoint,
    used: int,
    skipped: int,
) -> dict:
    result = _level(ours, prior, hazards, label_map, OVERALL)
    conditions = sorted(k for k in ours.groups if k != OVERALL)
    if conditions:
        result["conditions"] = {
            c: _level(ours, prior, hazards, label_map, c) for c in conditions
        }
    result.update(frames=used, frames_without_gt=skipped, checkpoint=str(checkpoint))
    return result
