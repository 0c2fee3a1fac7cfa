"""The prequential position-free AUROC: on the lattice it samples, it is the position-free
AUROC of a ``LocationHistogram`` over the same frames (windows, tails, segments within the
horizon, against a brute-force count beyond it); position alone scores exactly 0.5 where a
coarse grid of every pixel would not; a narrow band of scores keeps its figure; a saved
state resumes it, and one saved before it existed loads with it empty."""

from __future__ import annotations

import numpy as np
import pytest

from online_trav.config import load_config
from online_trav.eval import prequential_state
from online_trav.eval.position_free import LocationHistogram
from online_trav.eval.prequential import RECENT, TAIL, WINDOW, Prequential
from online_trav.eval.prequential_locations import lattice
from online_trav.frames import IGNORE

GRID = (6, 10)
SETTINGS = [
    "online.eval_window=3",
    "online.eval_tail=4",
    "online.recovery_window=2",
    f"online.eval_location_grid=[{GRID[0]}, {GRID[1]}]",
]
BINS = 64  # scores lie on these bins' centres, so a histogram of them is exact


def _stream(seed: int, frames: int, shape: tuple[int, int] = (12, 20)):
    """Ground truth with ignored pixels, and scores that lean towards it, on bin centres."""
    rng = np.random.default_rng(seed)
    gt = rng.choice(np.array([0, 1, 2, IGNORE], np.uint8), size=(frames, *shape))
    level = np.clip(rng.integers(0, BINS, gt.shape) + 24 * (gt == 1), 0, BINS - 1)
    return (level + 0.5) / BINS, gt


def _sampled(scores: np.ndarray, gt: np.ndarray, frames) -> LocationHistogram:
    """A position-free histogram of ``frames``'s pixels at the prequential's lattice."""
    pixels = lattice(gt.shape[1:], GRID)
    hist = LocationHistogram(BINS, GRID, calibrate=0)
    for i in frames:
        hist.add(np.take(scores[i], pixels), np.take(gt[i], pixels))
    return hist


def _brute(scores: np.ndarray, gt: np.ndarray, frames, horizon: int) -> tuple[float, float]:
    """(concordant, pairs) of every (traversable, not traversable) pair at one lattice
    location in two of ``frames`` at most ``horizon`` apart, ties half."""
    pixels = lattice(gt.shape[1:], GRID).ravel()
    s, g = (a.reshape(len(a), -1)[:, pixels] for a in (scores, gt))
    concordant = pairs = 0.0
    for a in frames:
        for b in frames:
            if a == b or abs(a - b) > horizon:
                continue
            good = (g[a] == 1) & (g[b] != 1) & (g[b] != IGNORE)
            pairs += good.sum()
            concordant += ((s[a] > s[b]) + 0.5 * (s[a] == s[b]))[good].sum()
    return concordant, pairs


def _run(scores: np.ndarray, gt: np.ndarray, split: int, settings=SETTINGS) -> Prequential:
    pre = Prequential(load_config(None, settings))
    for i in range(len(gt)):
        pre.add(i, "a" if i < split else "b", scores[i], gt[i], 0)
    return pre


def test_prequential_position_free_figures_equal_a_location_histogram_of_their_frames():
    scores, gt = _stream(0, frames=14)
    pre = _run(scores, gt, split=9)
    for row in pre.series:  # the running window's, every frame
        i, start = row["frame"], 0 if row["frame"] < 9 else 9
        frames = range(max(start, i - 2), i + 1)
        expected = _sampled(scores, gt, frames).auroc()
        assert row["position_free_auroc"] == (expected and round(expected, 4))
    a, b = pre.segments
    assert not a.locations.open and b.locations.open  # an ended segment keeps no frames
    assert a.locations.auroc(TAIL) == _sampled(scores, gt, range(5, 9)).auroc()
    assert b.locations.auroc(WINDOW) == _sampled(scores, gt, range(11, 14)).auroc()
    assert b.locations.auroc(RECENT) == _sampled(scores, gt, range(12, 14)).auroc()
    assert b.locations.auroc() == _sampled(scores, gt, range(9, 14)).auroc()  # within 4
    concordant, pairs = _brute(scores, gt, range(9), horizon=4)  # a is longer: pairs <= 4 apart
    assert a.locations.auroc() == pytest.approx(concordant / pairs, abs=1e-12)
    summary = pre.summary()
    tails = [_sampled(scores, gt, range(i, i + 4)).auroc() for i in range(6)]
    first = summary["segments"][0]
    assert first["best_tail_position_free_auroc"] == round(max(tails), 4)
    assert first["tail"]["position_free_auroc"] == round(tails[-1], 4)
    assert first["reference"]["position_free_auroc"] == 0.5
    assert first["tail"]["reference"]["position_free_auroc"] == 0.5
    both = np.add(_brute(scores, gt, range(9), 4), _brute(scores, gt, range(9, 14), 4))
    assert summary["overall"]["position_free_auroc"] == round(both[0] / both[1], 4)
    assert summary["overall"]["reference"]["position_free_auroc"] == 0.5


def test_a_score_of_the_pixel_position_scores_one_half_where_a_coarse_grid_would_not():
    """Any function of the full-resolution (row, column), smooth or not: every prequential
    position-free figure is exactly 0.5, while counting each cell's every pixel on one
    location (``LocationHistogram`` on the same grid) ranks the rows inside a cell."""
    _, gt = _stream(1, frames=12)
    rows, cols = np.mgrid[0 : gt.shape[1], 0 : gt.shape[2]]
    for of_position in (
        rows / gt.shape[1] + 0.01 * cols,
        np.random.default_rng(2).random(rows.shape),
    ):
        scores = np.broadcast_to(of_position, gt.shape)
        pre = _run(scores, gt, split=7)
        assert {r["position_free_auroc"] for r in pre.series} - {None} == {0.5}
        summary = pre.summary()
        figures = [summary["overall"]] + summary["segments"]
        figures += [s["tail"] for s in summary["segments"]]
        assert all(f["position_free_auroc"] == 0.5 for f in figures)
    leaky = LocationHistogram(1000, GRID, calibrate=0)
    for g in gt:
        leaky.add(rows / gt.shape[1], g)
    assert leaky.auroc() != 0.5


def test_a_narrow_band_of_scores_keeps_its_position_free_figure():
    """Scores in [0.98, 1] (a bank readout's cosines): no bins tie them."""
    scores, gt = _stream(3, frames=5)
    narrow = 0.98 + 0.02 * scores
    pre = _run(narrow, gt, split=5, settings=SETTINGS + ["online.eval_tail=5"])
    exact = _sampled(scores, gt, range(5)).auroc()  # the same ranking, spread over [0, 1]
    assert exact > 0.6
    assert pre.summary()["segments"][0]["position_free_auroc"] == round(exact, 4)


def test_a_resumed_state_keeps_the_position_free_figures_and_an_older_one_starts_them(tmp_path):
    scores, gt = _stream(4, frames=16)
    config = load_config(None, SETTINGS)
    pre = _run(scores[:10], gt[:10], split=6)
    path = tmp_path / prequential_state.STATE_NAME
    prequential_state.save(pre, path)
    back = prequential_state.load(config, path)
    assert back.summary() == pre.summary()
    for i in range(10, 16):
        pre.add(i, "b", scores[i], gt[i], 1)
        back.add(i, "b", scores[i], gt[i], 1)
    assert back.summary() == pre.summary() and back.series == pre.series
    assert pre.series[-1]["position_free_auroc"] is not None
    # a state written before the position-free figures: without their arrays and keys
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files if "location" not in k}
    meta = prequential_state.json.loads(arrays["meta"].tobytes().decode())
    del meta["location_grid"]
    for seg in meta["segments"]:
        del seg["best_tail_position_free_auroc"], seg["location_frames"]
    arrays["meta"] = np.frombuffer(prequential_state.json.dumps(meta).encode(), np.uint8)
    np.savez(path, **arrays)
    old = prequential_state.load(config, path)
    assert old.summary()["segments"][1]["position_free_auroc"] is None  # starts empty
    assert old.summary()["segments"][1]["within_row_auroc"] is not None
    for i in range(10, 16):
        old.add(i, "b", scores[i], gt[i], 1)
    concordant, pairs = _brute(scores, gt, range(10, 16), horizon=4)
    assert old.segments[1].locations.auroc() == pytest.approx(concordant / pairs, abs=1e-12)
    old.figure()  # series rows without the figure draw a gap
    other = load_config(None, SETTINGS[:-1] + ["online.eval_location_grid=[3, 5]"])
    prequential_state.save(pre, path)
    with pytest.raises(ValueError, match="made with other evaluation bins or location grid"):
        prequential_state.load(other, path)


def test_the_prequential_plot_draws_and_labels_the_position_free_curves():
    scores, gt = _stream(5, frames=6)
    fig = _run(scores, gt, split=6).figure()
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "online model, position-free" in labels and "row prior, position-free" in labels
    styles = {line.get_label(): line.get_linestyle() for line in fig.axes[0].get_lines()}
    assert styles["online model, position-free"] == "-."
