"""The position-free AUROC: position alone scores exactly one half, a perfect score one, and
the streaming histogram agrees with a brute-force pair count; the priors' figures from
per-location totals agree with scoring their maps pixel by pixel."""

from __future__ import annotations

import numpy as np
import pytest

from online_trav.eval.metrics import RowHistogram, ScoreHistogram
from online_trav.eval.position_free import (
    LocationHistogram,
    fixed_map_figures,
    label_frequency,
    position_prior,
)
from online_trav.frames import IGNORE


def _frames(seed: int, frames: int = 6, rows: int = 5, width: int = 7) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.choice(np.array([0, 1, 2, IGNORE], np.uint8), size=(frames, rows, width))


def _histogram(
    scores: np.ndarray, gt: np.ndarray, bins: int, grid=None, calibrate: int = 0
) -> LocationHistogram:
    hist = LocationHistogram(bins, grid, calibrate)
    for s, g in zip(scores, gt, strict=True):
        hist.add(s, g)
    return hist


def test_any_function_of_the_pixel_location_scores_exactly_one_half():
    gt = _frames(0, frames=10, rows=12, width=16)
    rng = np.random.default_rng(1)
    for _ in range(3):
        of_location = rng.random(gt.shape[1:])
        scores = np.broadcast_to(of_location, gt.shape)
        assert _histogram(scores, gt, 64).auroc() == 0.5


def test_perfect_scores_reach_one_and_inverted_ones_zero():
    gt = _frames(2)
    perfect = (gt == 1).astype(np.float32)
    assert _histogram(perfect, gt, 8).auroc() == 1.0
    assert _histogram(1 - perfect, gt, 8).auroc() == 0.0
    assert _histogram(perfect, np.ones_like(gt), 8).auroc() is None


def test_position_free_auroc_counts_the_pairs_of_each_location():
    """Against a brute-force count of every (traversable, not traversable) pair at one pixel
    location in two frames, ties half; scores on bin centres, so binning is exact."""
    bins = 10
    gt = _frames(3)
    scores = (np.random.default_rng(4).integers(0, bins, gt.shape) + 0.5) / bins
    concordant = pairs = 0.0
    for r in range(gt.shape[1]):
        for c in range(gt.shape[2]):
            g, s = gt[:, r, c], scores[:, r, c]
            for p in s[g == 1]:
                for n in s[(g != 1) & (g != IGNORE)]:
                    concordant += 1.0 if p > n else 0.5 if p == n else 0.0
                    pairs += 1
    hist = _histogram(scores, gt, bins)
    assert hist.auroc() == pytest.approx(concordant / pairs, abs=1e-12)
    merged = _histogram(scores[:3], gt[:3], bins)
    merged.merge(_histogram(scores[3:], gt[3:], bins))
    assert merged.auroc() == hist.auroc()


def test_bins_at_score_quantiles_keep_a_narrow_band_of_scores_apart():
    """A model whose scores all lie in [0.98, 1] (cosines near 1): equal bins tie every
    pair and report 0.5; bins at the first pixels' quantiles keep the exact figure."""
    gt = _frames(8, frames=12, rows=6, width=8)
    rng = np.random.default_rng(9)
    scores = 0.98 + 0.02 * np.clip(0.4 * (gt == 1) + 0.6 * rng.random(gt.shape), 0, 1)
    exact = _histogram(scores, gt, 100_000).auroc()
    assert _histogram(scores, gt, 16).auroc() == 0.5
    calibrated = _histogram(scores, gt, 16, calibrate=100)
    assert calibrated.auroc() == pytest.approx(exact, abs=0.02) and exact > 0.7
    assert len(calibrated.edges) == 15


def test_a_coarser_grid_maps_frames_by_relative_position():
    gt = _frames(5, rows=8, width=8)
    scores = np.random.default_rng(6).random(gt.shape)
    coarse = _histogram(scores, gt, 16, grid=(4, 4))
    assert coarse.grid == (4, 4) and coarse.pos.shape == (16, 16)
    assert int(coarse.pos.sum() + coarse.neg.sum()) == int((gt != IGNORE).sum())
    with pytest.raises(ValueError, match="grids"):
        coarse.merge(_histogram(scores, gt, 16))


def test_fixed_map_figures_equal_the_map_scored_pixel_by_pixel():
    gt = _frames(7, frames=8, rows=6, width=9)
    hist = _histogram(np.zeros(gt.shape), gt, 4)
    pos, neg = hist.totals()
    prior = position_prior(pos, neg)
    figures = fixed_map_figures(prior, pos, neg)
    pixels, rows = ScoreHistogram(100_000), RowHistogram(100_000)
    for g in gt:
        pixels.add(prior, g)
        rows.add(prior, g)
    assert figures["auroc"] == pytest.approx(pixels.metrics()["auroc"], abs=1e-4)
    assert figures["within_row_auroc"] == pytest.approx(rows.auroc(), abs=1e-4)
    assert figures["maxf"] == pytest.approx(pixels.metrics()["maxf"], abs=1e-4)
    assert figures["position_free_auroc"] == 0.5


def test_label_frequency_counts_positives_per_location_at_any_mask_size():
    masks = [np.zeros((4, 4), np.uint8), np.zeros((8, 8), np.uint8)]
    masks[0][3, :2] = 1
    masks[1][6:, :4] = 1  # the same place, twice the resolution
    freq = label_frequency(masks, (4, 4))
    assert freq[3, 0] == pytest.approx(1.0) and freq[3, 1] == pytest.approx(1.0)
    assert freq[0, 0] == 0.0 and freq.shape == (4, 4)
    with pytest.raises(ValueError, match="at least one"):
        label_frequency([], (4, 4))
