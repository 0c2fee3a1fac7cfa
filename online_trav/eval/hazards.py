"""The hazard figure: does the score put a hazard on the route below the ground around it?

A rock, log, puddle or mud hole on the trail lies where the trail usually lies, so a score
of position alone (the row, 2-D and label-position priors) scores it as high as the trail
around it: the pixel figures cannot tell a model that sees hazards from one that learned
where the trail is. Each hazard a frame shows (``Frame.gt_hazards``, numbered pixels) with
at least ``min_pixels`` valid pixels makes a *view*: its pixels (gt != 255) and the
traversable pixels (gt == 1) in a window around it, the hazard's bounding box grown on each
side by ``window`` times its larger side (at least ``MIN_MARGIN`` pixels) and clipped to
the image. The **hazard AUROC** is the share of (traversable, hazard) pixel pairs of one
view in which the traversable pixel scores higher (ties half), pooled over views and
weighted by their pair counts, exact per view. A view is **flagged** when the median score
of its hazard pixels is below the scorer's decision threshold, and **missed** otherwise:
the hazards the scorer would drive into. A view without traversable pixels in its window
counts there but gives no pairs.

Memory: a model's figures are made exactly as frames come and kept per view (six numbers,
40 bytes: a million views in 40 MB), with the set of distinct hazards. The priors are maps
known only after the pass (the 2-D prior is fitted on the frames), so each view's window
is kept as two bit masks (a quarter byte a window pixel: at most 25 KB for a 192 x 512
frame, a few hundred bytes for a small hazard far ahead); past ``STORED_VIEWS`` views a
uniform sample of them is kept (reservoir sampling, seeded), so a prior's figures are exact
up to that many views and an unbiased estimate beyond (at most about 100 MB at 192 x 512,
typically a few MB).
"""

from __future__ import annotations

from array import array
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from online_trav.eval.metrics import rank_u
from online_trav.eval.position_free import location_index
from online_trav.frames import IGNORE

MIN_MARGIN = 8
"""Pixels a view's window reaches past its hazard's box at least: a hazard of a few pixels
far ahead still has ground around it to be compared with."""
STORED_VIEWS = 4096
"""Views whose windows are kept for the priors' figures; beyond, a uniform sample of them."""

ScoreOf = Callable[[tuple[int, int]], np.ndarray]
"""A score of position alone: the score map of a frame of the given (height, width)."""


@dataclass(frozen=True)
class View:
    """One hazard in one frame: its number, its window (row and column slices of the frame)
    and, on the window, the masks of its valid hazard pixels and of traversable pixels."""

    number: int
    rows: slice
    cols: slice
    hazard: np.ndarray
    traversable: np.ndarray


def hazard_views(gt: np.ndarray, hazards: np.ndarray, min_pixels: int, window: float) -> list[View]:
    """The views of a frame: one per hazard number with at least ``min_pixels`` pixels whose
    gt is not 255. The box is that of all the hazard's pixels, ignored ones included (the
    ignore band at a border hides part of a hazard, not its extent)."""
    gt, hazards = np.asarray(gt), np.asarray(hazards)
    if hazards.shape != gt.shape or gt.ndim != 2:
        raise ValueError(f"hazard map {hazards.shape} and ground truth {gt.shape} differ")
    height, width = gt.shape
    flat = np.flatnonzero(hazards)
    numbers = hazards.ravel()[flat]
    order = np.argsort(numbers, kind="stable")
    flat, numbers = flat[order], numbers[order]
    starts = np.flatnonzero(np.r_[True, np.diff(numbers) != 0])
    valid = gt.ravel() != IGNORE
    views = []
    for number, pixels in zip(numbers[starts], np.split(flat, starts[1:]), strict=True):
        if np.count_nonzero(valid[pixels]) < min_pixels:
            continue
        r, c = np.divmod(pixels, width)
        side = max(np.ptp(r), np.ptp(c)) + 1
        margin = max(MIN_MARGIN, int(np.ceil(window * side)))
        rows = slice(max(0, int(r.min()) - margin), min(height, int(r.max()) + 1 + margin))
        cols = slice(max(0, int(c.min()) - margin), min(width, int(c.max()) + 1 + margin))
        part = gt[rows, cols]
        hazard = (hazards[rows, cols] == number) & (part != IGNORE)
        views.append(View(int(number), rows, cols, hazard, part == 1))
    return views


def _view_stats(part: np.ndarray, hazard: np.ndarray, traversable: np.ndarray):
    """(U of the traversable pixels over the hazard's, pairs, median hazard score) of the
    scores ``part`` of one view's window."""
    below, above = part[traversable], part[hazard]
    return rank_u(below, above), float(below.size) * above.size, float(np.median(above))


def _figures(u, pairs, medians, threshold: float, ids, pixels) -> dict:
    """The figures of views given by their U, pair counts, median hazard scores, hazard ids
    and valid hazard pixels."""
    u, pairs, medians = (np.asarray(a, dtype=np.float64) for a in (u, pairs, medians))
    flagged = float(np.mean(medians < threshold)) if medians.size else None
    return {
        "auroc": float(u.sum() / pairs.sum()) if pairs.sum() else None,
        "flagged_share": flagged,
        "missed_share": None if flagged is None else 1.0 - flagged,
        "views": int(medians.size),
        "hazards": len(set(np.asarray(ids).tolist())),
        "pixels": int(np.sum(pixels, dtype=np.int64)),
    }


def location_map(score_map: np.ndarray) -> ScoreOf:
    """A map on a location grid (the 2-D and label-position priors) as a ``ScoreOf``: frames
    of another size map onto the grid by relative position, as ``LocationHistogram``'s do."""
    return lambda shape: score_map.ravel()[location_index(shape, score_map.shape)]


class HazardFigures:
    """Streaming hazard figures of one scorer, overall (condition None) and per
    ``frame.condition``: fed each frame's scores, gt and hazard map; ``figures`` gives the
    scorer's own, ``prior_figures`` those of a score of position alone on the same views
    once its map is known."""

    def __init__(self, min_pixels: int, window: float, stored_views: int = STORED_VIEWS):
        self.min_pixels, self.window, self.stored_views = min_pixels, window, stored_views
        self._conditions: dict[str | None, int] = {}  # those whose frames had hazard maps
        self._ids: dict[tuple[str, int], int] = {}  # (sequence, number) of each hazard
        self._columns = {  # per view
            "condition": array("i"), "id": array("i"), "pixels": array("q"),
            "u": array("d"), "pairs": array("d"), "median": array("d"),
        }
        self._stored: list[tuple[int, tuple[int, int], slice, slice, np.ndarray]] = []
        self._rng = np.random.default_rng(0)

    def add(
        self,
        condition: str | None,
        scores: np.ndarray,
        gt: np.ndarray,
        hazards: np.ndarray,
        sequence: str = "",
    ) -> None:
        """One frame: ``hazards`` is its ``gt_hazards`` (0 none, k > 0 hazard k); hazard
        numbers are told apart per ``sequence``."""
        scores, gt = np.asarray(scores), np.asarray(gt)
        if scores.shape != gt.shape:
            raise ValueError(f"score shape {scores.shape} and ground truth {gt.shape} differ")
        for name in (None, condition):
            self._conditions.setdefault(name, len(self._conditions))
        columns = self._columns
        for view in hazard_views(gt, hazards, self.min_pixels, self.window):
            u, pairs, median = _view_stats(scores[view.rows, view.cols], view.hazard,
                                           view.traversable)
            self._keep(len(columns["u"]), gt.shape, view)
            columns["condition"].append(self._conditions[condition])
            columns["id"].append(self._ids.setdefault((sequence, view.number), len(self._ids)))
            columns["pixels"].append(int(view.hazard.sum()))
            for name, value in (("u", u), ("pairs", pairs), ("median", median)):
                columns[name].append(value)

    def _keep(self, index: int, shape: tuple[int, int], view: View) -> None:
        """Keep the view's window for the priors (algorithm R past ``stored_views``)."""
        slot = index if index < self.stored_views else int(self._rng.integers(index + 1))
        if slot >= self.stored_views:
            return
        bits = np.packbits(np.concatenate([view.hazard.ravel(), view.traversable.ravel()]))
        kept = (index, shape, view.rows, view.cols, bits)
        if slot == len(self._stored):
            self._stored.append(kept)
        else:
            self._stored[slot] = kept

    def seen(self, condition: str | None) -> bool:
        """Whether frames of ``condition`` (None: any) carried hazard maps."""
        return condition in self._conditions

    def _mine(self, condition: str | None) -> np.ndarray:
        """Per view, whether it belongs to ``condition`` (None: every view)."""
        of = np.asarray(self._columns["condition"], dtype=np.int32)
        if condition is None:
            return np.ones(of.size, bool)
        return of == self._conditions.get(condition, -1)

    def figures(self, condition: str | None, threshold: float) -> dict:
        """The scorer's figures; ``threshold``: its decision threshold at that level."""
        mine = self._mine(condition)
        u, pairs, median, ids, pixels = (
            np.asarray(self._columns[k])[mine] for k in ("u", "pairs", "median", "id", "pixels")
        )
        return _figures(u, pairs, median, threshold, ids, pixels)

    def prior_figures(self, condition: str | None, score_of: ScoreOf, threshold: float) -> dict:
        """The figures of a score of position alone on the kept views of ``condition``;
        ``threshold``: that score's decision threshold at that level."""
        mine = self._mine(condition)
        maps: dict[tuple[int, int], np.ndarray] = {}
        stats, ids, pixels = [], [], []
        for index, shape, rows, cols, bits in self._stored:
            if not mine[index]:
                continue
            if shape not in maps:
                maps[shape] = np.asarray(score_of(shape), dtype=np.float64)
            part = maps[shape][rows, cols]
            masks = np.unpackbits(bits, count=2 * part.size).astype(bool)
            stats.append(_view_stats(part, *masks.reshape(2, *part.shape)))
            ids.append(self._columns["id"][index])
            pixels.append(self._columns["pixels"][index])
        u, pairs, median = np.reshape(stats, (-1, 3)).T
        return _figures(u, pairs, median, threshold, ids, pixels)
