"""Pixel metrics against scikit-learn, the streaming form against the exact one, and the row
prior's figures on CamVid (the reference the learner has to beat)."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import average_precision_score, precision_recall_curve, roc_auc_score

from online_trav.config import load_config
from online_trav.eval.metrics import (
    RowHistogram,
    ScoreHistogram,
    binned_counts,
    exact_metrics,
    row_prior,
    row_prior_counts,
    valid_pixels,
)
from online_trav.eval.prequential import Prequential
from online_trav.frames import IGNORE


def _data(seed: int, quantised: bool) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    gt = (rng.random((6, 40, 50)) < 0.4).astype(np.uint8)
    scores = np.clip(0.5 * gt + rng.normal(0.25, 0.25, gt.shape), 0, 1)
    if quantised:  # many ties, as upsampled score maps have
        scores = np.round(scores * 20) / 20
    gt[:, :3] = IGNORE
    return scores, gt


def _sklearn(scores: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    keep = gt != IGNORE
    y, s = gt[keep] == 1, scores[keep]
    prec, rec, thr = precision_recall_curve(y, s)
    f1 = 2 * prec * rec / np.maximum(prec + rec, 1e-12)
    best = int(np.argmax(f1[:-1]))
    pred = s >= thr[best]
    tp, fp = (pred & y).sum(), (pred & ~y).sum()
    fn, tn = (~pred & y).sum(), (~pred & ~y).sum()
    return {
        "auroc": roc_auc_score(y, s), "ap": average_precision_score(y, s), "maxf": f1[best],
        "pre": tp / (tp + fp), "rec": tp / (tp + fn), "fpr": fp / (fp + tn), "fnr": fn / (tp + fn),
    }


@pytest.mark.parametrize("quantised", [False, True])
def test_exact_and_streaming_agree_with_sklearn(quantised):
    scores, gt = _data(0, quantised)
    expected = _sklearn(scores, gt)
    hist = ScoreHistogram(100_000)
    for s, g in zip(scores, gt, strict=True):  # streamed frame by frame
        hist.add(s, g)
    for got in (exact_metrics(scores, gt), hist.metrics()):
        for key, value in expected.items():
            assert got[key] == pytest.approx(value, abs=1e-3), key
    assert hist.pixels == int((gt != IGNORE).sum())


def test_merged_histograms_equal_one_histogram():
    scores, gt = _data(1, False)
    whole, a, b = ScoreHistogram(1000), ScoreHistogram(1000), ScoreHistogram(1000)
    whole.add(scores, gt)
    a.add(scores[:3], gt[:3])
    b.add(scores[3:], gt[3:])
    a.merge(b)
    assert a.metrics() == whole.metrics()


def test_perfect_and_inverted_scores():
    gt = np.array([[1, 1, 0, 0, IGNORE]], dtype=np.uint8)
    perfect = exact_metrics(np.array([[0.9, 0.8, 0.2, 0.1, 0.0]]), gt)
    assert perfect["auroc"] == 1 and perfect["maxf"] == 1 and perfect["fpr"] == 0
    inverted = exact_metrics(np.array([[0.1, 0.2, 0.8, 0.9, 1.0]]), gt)
    assert inverted["auroc"] == 0


def test_errors_name_the_problem():
    with pytest.raises(ValueError, match="both classes"):
        exact_metrics(np.ones((2, 2)), np.ones((2, 2), dtype=np.uint8))
    with pytest.raises(ValueError, match="shape"):
        exact_metrics(np.ones((2, 3)), np.ones((2, 2), dtype=np.uint8))


def test_row_prior_reference_on_camvid(camvid_dir):
    import cv2

    hist = ScoreHistogram(100_000)
    for path in sorted((camvid_dir / "valannot").glob("*.png"))[70:]:
        classes = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        gt = np.where(classes == 11, IGNORE, classes == 3).astype(np.uint8)
        hist.add(row_prior(*gt.shape), gt)
    m = hist.metrics()
    assert (round(m["auroc"], 3), round(m["maxf"], 3), round(m["ap"], 3)) == (0.976, 0.876, 0.951)
    prior = row_prior(4, 3)
    assert prior[-1, 0] == 1 and prior[0, 0] == 0 and prior.shape == (4, 3)


@pytest.mark.parametrize("height", [1, 7, 192])
def test_the_row_prior_binned_by_rows_counts_as_binned_by_pixels(height):
    rng = np.random.default_rng(height)
    gt = rng.choice(np.array([0, 1, 2, IGNORE], np.uint8), size=(height, 33))
    for bins in (10, 1000, 100_000):
        by_pixels = binned_counts(*valid_pixels(row_prior(*gt.shape), gt), bins)
        by_rows = row_prior_counts(gt, bins)
        for a, b in zip(by_rows, by_pixels, strict=True):
            np.testing.assert_array_equal(a, b)
        assert by_rows[0].sum() == (gt == 1).sum() and by_rows[1].sum() == np.isin(gt, (0, 2)).sum()


def test_recovery_needs_a_full_window_of_the_new_condition():
    """A few good frames right after a change must not count as recovered."""
    config = load_config(None, ["online.eval_window=5", "online.eval_tail=5"])
    pq = Prequential(config)
    gt = np.zeros((4, 4), np.uint8)
    gt[2:] = 1
    right = gt.astype(np.float32)
    wrong = 1.0 - right
    for i in range(10):  # condition a: always right
        pq.add(i, "a", right, gt, 0)
    for i in range(10, 20):  # condition b: right twice, wrong three times, then right
        pq.add(i, "b", right if i < 12 or i >= 15 else wrong, gt, 0)
    rec = {s["condition"]: s["recovery_frames"] for s in pq.summary()["segments"]}
    assert rec["a"] == 4  # first full window: frames 0..4
    assert rec["b"] == 9  # the window 15..19 is the first full one above target


def test_within_row_recovery_is_measured_on_the_short_window():
    """After a change, recovery in rows counts from the first full ``recovery_window``."""
    config = load_config(
        None, ["online.eval_window=5", "online.eval_tail=5", "online.recovery_window=3"]
    )
    pq = Prequential(config)
    gt = np.zeros((4, 6), np.uint8)
    gt[:, 2:4] = 1  # traversable in the middle of every row: only within-row skill finds it
    right = gt.astype(np.float32)
    wrong = 1.0 - right
    for i in range(8):
        pq.add(i, "a", right, gt, 0)
    for i in range(8, 20):  # wrong for four frames, then right
        pq.add(i, "b", wrong if i < 12 else right, gt, 0)
    segments = {s["condition"]: s for s in pq.summary()["segments"]}
    assert segments["a"]["recovery_within_row_frames"] == 2  # frames 0..2: full and right
    assert segments["b"]["recovery_within_row_frames"] == 6  # frames 12..14, from 8
    assert pq.series[1]["recent_within_row_auroc"] is None  # not yet a full window


@pytest.mark.parametrize("window_bins", [1000, 999])  # coarsened from the fine bins, or not
def test_prequential_histograms_equal_binning_each_one_alone(window_bins):
    config = load_config(None, [f"online.eval_window_bins={window_bins}"])
    pre = Prequential(config)
    rng = np.random.default_rng(3)
    gt = (rng.random((24, 40)) < 0.4).astype(np.uint8)
    gt[:3] = IGNORE
    score = rng.random((24, 40)).astype(np.float32)
    pre.add(0, "a", score, gt, 0)
    seg = pre.segments[0]
    for hist, values in ((seg.model, score), (seg.prior, row_prior(24, 40))):
        alone = ScoreHistogram(hist.bins)
        alone.add(values, gt)
        assert np.array_equal(hist.pos, alone.pos) and np.array_equal(hist.neg, alone.neg)
    window = ScoreHistogram(window_bins)
    window.add(score, gt)
    neg, pos = seg.score_window[0].queue[-1]  # the frame's coarse model counts
    assert np.array_equal(pos, window.pos)
    assert np.array_equal(neg, window.neg)


# --- the within-row AUROC -----------------------------------------------------------------
def _frames(seed: int, frames: int = 5, rows: int = 6, width: int = 7) -> np.ndarray:
    """Ground truth of a few small frames, with ignored pixels."""
    rng = np.random.default_rng(seed)
    return rng.choice(np.array([0, 1, 2, IGNORE], np.uint8), size=(frames, rows, width))


def _row_histogram(scores: np.ndarray, gt: np.ndarray, bins: int) -> RowHistogram:
    hist = RowHistogram(bins)
    for s, g in zip(scores, gt, strict=True):
        hist.add(s, g)
    return hist


def test_any_function_of_the_row_scores_exactly_one_half():
    gt = _frames(0, frames=8, rows=30, width=40)
    rng = np.random.default_rng(1)
    for _ in range(3):  # the row prior and random functions of the row
        of_row = rng.random(gt.shape[1])
        scores = np.broadcast_to(of_row[None, :, None], gt.shape)
        assert _row_histogram(scores, gt, 1000).auroc() == 0.5
    prior = np.broadcast_to(row_prior(*gt.shape[1:]), gt.shape)
    assert _row_histogram(prior, gt, 1000).auroc() == 0.5


def test_perfect_scores_reach_one_and_a_single_class_gives_none():
    gt = _frames(2)
    perfect = (gt == 1).astype(np.float32)
    assert _row_histogram(perfect, gt, 10).auroc() == 1.0
    assert _row_histogram(1 - perfect, gt, 10).auroc() == 0.0
    assert _row_histogram(perfect, np.ones_like(gt), 10).auroc() is None


def test_within_row_auroc_counts_the_pairs_of_each_row():
    """Against a brute-force count: every (traversable, not traversable) pair of pixels in
    the same row of any frames, ties half; scores on bin centres, so binning is exact."""
    bins = 10
    gt = _frames(3)
    rng = np.random.default_rng(4)
    scores = (rng.integers(0, bins, gt.shape) + 0.5) / bins
    concordant = pairs = 0.0
    for row in range(gt.shape[1]):
        g, s = gt[:, row].ravel(), scores[:, row].ravel()
        for p in s[g == 1]:
            for n in s[(g != 1) & (g != IGNORE)]:
                concordant += 1.0 if p > n else 0.5 if p == n else 0.0
                pairs += 1
    hist = _row_histogram(scores, gt, bins)  # frames wait, then are counted in batches
    assert hist.pairs == pairs
    assert hist.auroc() == pytest.approx(concordant / pairs, abs=1e-12)


def test_merged_row_histograms_equal_one_and_other_heights_map_by_relative_row():
    gt = _frames(5, rows=8)
    scores = np.random.default_rng(6).random(gt.shape)
    whole, a, b = (
        _row_histogram(scores, gt, 50),
        _row_histogram(scores[:2], gt[:2], 50),
        _row_histogram(scores[2:], gt[2:], 50),
    )
    a.merge(b)
    assert np.array_equal(a.pos, whole.pos) and np.array_equal(a.neg, whole.neg)
    # a frame twice as high: rows 2k and 2k + 1 fall in row k, as if side by side
    half = RowHistogram(50)
    half.add(scores[0, ::2], gt[0, ::2])
    half.add(scores[1], gt[1])
    side = RowHistogram(50)
    side.add(scores[0, ::2], gt[0, ::2])
    side.add(scores[1].reshape(4, -1), gt[1].reshape(4, -1))
    assert half.rows == 4
    assert np.array_equal(half.pos, side.pos) and np.array_equal(half.neg, side.neg)


@pytest.mark.parametrize("window_row_bins", [50, 33])  # coarse cells of the fine ones, or not
def test_prequential_within_row_figures_equal_row_histograms_of_their_frames(window_row_bins):
    config = load_config(
        None,
        [
            "online.eval_window=3",
            "online.eval_tail=4",
            f"online.eval_window_row_bins={window_row_bins}",
        ],
    )
    pre = Prequential(config)
    gt = _frames(7, frames=9, rows=12, width=20)
    scores = np.clip(0.3 * (gt == 1) + np.random.default_rng(8).random(gt.shape), 0, 1)
    for i in range(6):
        pre.add(i, "a", scores[i], gt[i], 0)
    for i in range(6, 9):
        pre.add(i, "b", scores[i], gt[i], 0)
    seg = pre.segments[0]
    assert len(seg.row_window.queue) == 3 and len(seg.row_tail.queue) == 4  # constant memory
    for total, first in ((seg.row_window.total, 3), (seg.row_tail.total, 2)):
        alone = _row_histogram(scores[first:6], gt[first:6], window_row_bins)
        assert np.array_equal(total.pos, alone.pos) and np.array_equal(total.neg, alone.neg)
    summary = pre.summary()
    a = summary["segments"][0]
    fine = config.evaluation.row_bins
    assert a["within_row_auroc"] == round(_row_histogram(scores[:6], gt[:6], fine).auroc(), 4)
    assert a["tail"]["within_row_auroc"] == round(seg.row_tail.total.auroc(), 4)
    windows = [_row_histogram(scores[i : i + 4], gt[i : i + 4], window_row_bins) for i in range(3)]
    assert a["best_tail_within_row_auroc"] == round(max(w.auroc() for w in windows), 4)
    assert a["reference"]["within_row_auroc"] == a["tail"]["reference"]["within_row_auroc"] == 0.5
    overall = summary["overall"]
    assert overall["within_row_auroc"] == round(_row_histogram(scores, gt, fine).auroc(), 4)
    assert overall["reference"]["within_row_auroc"] == 0.5
    last = _row_histogram(scores[6:], gt[6:], window_row_bins).auroc()
    assert pre.series[-1]["within_row_auroc"] == round(last, 4)
    assert pre.latest(8) is pre.series[-1] and pre.latest(7) is None


def test_prequential_state_saved_and_loaded_goes_on_as_if_never_stopped(tmp_path):
    """A killed run resumes its figures: the counts written to disk and read back give the
    same summary and series, and frames added after the load move both alike. A file that
    is not a state, or was made with other bins, is refused with its name."""
    from online_trav.eval import prequential_state

    config = load_config(None, ["online.eval_window=3", "online.eval_tail=4"])
    gt = _frames(9, frames=12, rows=12, width=20)
    scores = np.clip(0.3 * (gt == 1) + np.random.default_rng(9).random(gt.shape), 0, 1)
    pre = Prequential(config)
    for i in range(8):
        pre.add(i, "a" if i < 5 else "b", scores[i], gt[i], 0)
    path = tmp_path / prequential_state.STATE_NAME
    prequential_state.save(pre, path)
    back = prequential_state.load(config, path)
    assert back.summary() == pre.summary() and prequential_state.last_frame(back) == 7
    for i in range(8, 12):
        pre.add(i, "b", scores[i], gt[i], 1)
        back.add(i, "b", scores[i], gt[i], 1)
    assert back.summary() == pre.summary() and back.series == pre.series
    other = load_config(None, ["evaluation.bins=500"])
    with pytest.raises(ValueError, match=f"{path}: made with other evaluation bins"):
        prequential_state.load(other, path)
    path.write_bytes(b"not numpy")
    with pytest.raises(ValueError, match=f"{path}: not a prequential state"):
        prequential_state.load(config, path)
