"""The hazard figure: hazards scored below the ground around them reach AUROC 1 and are
flagged, inverted scores 0 and missed; a score of position alone gets, through the priors,
exactly what a brute-force pair count of its map gives; frames without hazard maps leave
every output as it was; windows are clipped at the border and small hazards dropped."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from online_trav.config import Config
from online_trav.eval import evaluate
from online_trav.eval.evaluate import evaluate_model, evaluate_models
from online_trav.eval.hazards import MIN_MARGIN, HazardFigures, hazard_views
from online_trav.eval.metrics import row_prior
from online_trav.eval.position_free import label_frequency, position_prior
from online_trav.experiments.compare import format_evaluation
from online_trav.experiments.report_output import markdown
from online_trav.frames import IGNORE, Frame

H, W = 24, 40


class _ImageScore:
    """A stand-in model: its score is the image's red channel / 255."""

    def score(self, image: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(image[None, ..., 0].astype(np.float32) / 255)


@pytest.fixture(autouse=True)
def _stand_in_models(monkeypatch):
    monkeypatch.setattr(evaluate, "load_model", lambda path: (_ImageScore(), None))


def _frame(index: int, gt, scores, hazards=None, condition=None) -> Frame:
    image = np.repeat(np.round(np.asarray(scores) * 255).astype(np.uint8)[..., None], 3, axis=2)
    return Frame(index, float(index), image, gt_mask=gt, gt_hazards=hazards, condition=condition)


def _scene(index: int, top: int, left: int, number: int = 1, size: int = 5):
    """A frame: sky (not traversable) above row 8, the trail below, a hazard of ``size`` x
    ``size`` pixels at (top, left) on it."""
    gt = np.ones((H, W), np.uint8)
    gt[:8] = 0
    hazards = np.zeros((H, W), np.uint16)
    hazards[top : top + size, left : left + size] = number
    gt[hazards > 0] = 0
    return gt, hazards


def _config(**evaluation) -> Config:
    return Config.model_validate({"evaluation": {"bins": 1000, "row_bins": 10,
                                                 "location_bins": 8, **evaluation}})


def _without(tree, key: str):
    if isinstance(tree, dict):
        return {k: _without(v, key) for k, v in tree.items() if k != key}
    return tree


def test_hazards_below_the_ground_around_them_score_one_and_are_flagged_inverted_zero():
    frames, inverted = [], []
    for i, (top, left) in enumerate([(12, 10), (14, 25), (16, 5)]):
        gt, hazards = _scene(i, top, left, number=i + 1)
        scores = np.where(gt == 1, 0.8, 0.2)  # hazard and sky alike, the trail above
        frames.append(_frame(i, gt, scores, hazards))
        flipped = np.where(hazards > 0, 0.9, scores)  # hazards above the trail
        inverted.append(_frame(i, gt, flipped, hazards))
    good = evaluate_model("m", frames, _config())["hazards"]
    assert good == {"auroc": 1.0, "flagged_share": 1.0, "missed_share": 0.0, "views": 3,
                    "hazards": 3, "pixels": 75}
    bad = evaluate_model("m", inverted, _config())["hazards"]
    assert bad["auroc"] == 0.0 and bad["flagged_share"] == 0.0 and bad["missed_share"] == 1.0


def test_ties_count_half_and_a_view_without_ground_around_it_counts_for_flagged_only():
    figures = HazardFigures(min_pixels=20, window=1.0)
    gt, hazards = _scene(0, 12, 10)
    figures.add(None, np.full((H, W), 0.5), gt, hazards)  # every pair a tie
    assert figures.figures(None, 0.6)["auroc"] == 0.5
    assert figures.figures(None, 0.6)["flagged_share"] == 1.0  # median 0.5 below 0.6
    assert figures.figures(None, 0.5)["flagged_share"] == 0.0  # not below: driven into
    walled = np.zeros((H, W), np.uint8)  # nothing traversable around it
    figures.add("night", np.zeros((H, W)), walled, hazards)
    night = figures.figures("night", 0.5)
    assert night["auroc"] is None and night["views"] == 1 and night["flagged_share"] == 1.0
    assert figures.figures(None, 0.5)["views"] == 2 and figures.figures(None, 0.5)["hazards"] == 1
    assert not figures.seen("snowy") and figures.seen("night") and figures.seen(None)


def _pair_share(score_map, gt, hazards, number, margin) -> tuple[float, float, float]:
    """Brute force: (concordant pairs, pairs, median hazard score) of one hazard's view."""
    r, c = np.nonzero(hazards == number)
    rows = slice(max(0, r.min() - margin), r.max() + 1 + margin)
    cols = slice(max(0, c.min() - margin), c.max() + 1 + margin)
    part, g, hz = score_map[rows, cols], gt[rows, cols], hazards[rows, cols]
    ground, hazard = part[g == 1], part[(hz == number) & (g != IGNORE)]
    concordant = sum(1.0 if t > h else 0.5 if t == h else 0.0 for t in ground for h in hazard)
    return concordant, float(ground.size * hazard.size), float(np.median(hazard))


def test_scores_of_position_alone_get_through_the_priors_what_their_maps_give():
    """Hazards at other places in each frame: the row, 2-D and label-position priors' hazard
    AUROC and flagged share equal a brute-force count on their maps, at each one's own MaxF
    threshold; a score of the row alone ties a hazard with the ground beside it."""
    rng = np.random.default_rng(0)
    scenes = [_scene(i, top, left) for i, (top, left) in enumerate([(10, 4), (12, 18), (15, 30),
                                                                    (9, 14)])]
    frames = [_frame(i, gt, rng.random((H, W)), hz) for i, (gt, hz) in enumerate(scenes)]
    masks = [rng.choice(np.array([0, 1, IGNORE], np.uint8), size=(H, W)) for _ in range(5)]
    result = evaluate_model("m", frames, _config(), label_masks=masks)
    pos = sum((gt == 1).astype(float) for gt, _ in scenes)
    neg = sum(((gt != 1) & (gt != IGNORE)).astype(float) for gt, _ in scenes)
    maps = {
        "reference": row_prior(H, W),
        "position_prior": position_prior(pos, neg),
        "label_position_prior": label_frequency(masks, (H, W)),
    }
    margin = max(MIN_MARGIN, 5)  # a 5-pixel hazard, window 1.0
    for key, score_map in maps.items():
        counts = np.array([_pair_share(score_map, gt, hz, 1, margin) for gt, hz in scenes])
        figures = result[key]["hazards"]
        assert figures["auroc"] == pytest.approx(counts[:, 0].sum() / counts[:, 1].sum())
        flagged = np.mean(counts[:, 2] < result[key]["threshold"])
        assert figures["flagged_share"] == pytest.approx(flagged)
        assert figures["views"] == 4 and figures["hazards"] == 1 and figures["pixels"] == 100
    # the rows above and below a hazard amid the trail balance: 0.5 exactly
    gt, hazards = _scene(0, 10, 18)
    gt[:8] = 1  # window rows 2 to 22: 8 above the hazard, 8 below
    alone = HazardFigures(20, 1.0)
    alone.add(None, np.zeros((H, W)), gt, hazards)
    assert alone.prior_figures(None, lambda shape: row_prior(*shape), 0.5)["auroc"] == 0.5


def test_frames_without_hazard_maps_leave_every_output_as_it_was():
    scenes = [_scene(i, 10 + i, 5 + 7 * i) for i in range(3)]
    rng = np.random.default_rng(1)
    scores = [rng.random((H, W)) for _ in scenes]
    conditions = ["dusk", "dusk", None]
    plain = [_frame(i, gt, s, None, c)
             for i, ((gt, _), s, c) in enumerate(zip(scenes, scores, conditions, strict=True))]
    marked = [_frame(i, gt, s, hz, c)
              for i, ((gt, hz), s, c) in enumerate(zip(scenes, scores, conditions, strict=True))]
    config = _config()
    before = evaluate_model("m", plain, config, reference="r", label_masks=[scenes[0][0]])
    after = evaluate_model("m", marked, config, reference="r", label_masks=[scenes[0][0]])
    assert "hazards" not in str(before)
    assert _without(after, "hazards") == before
    for level in (after, after["conditions"]["dusk"]):
        for scorer in (level, *(level[k] for k in ("reference", "position_prior",
                                                   "label_position_prior", "reference_model"))):
            assert 0 <= scorer["hazards"]["auroc"] <= 1
    assert after["hazards"]["views"] == 3 and after["conditions"]["dusk"]["hazards"]["views"] == 2
    assert after["reference_model"]["hazards"] == after["hazards"]  # the same stand-in
    table = format_evaluation(before).splitlines()
    assert "hazard" not in table[0] and table[0].endswith("AP")
    table = format_evaluation(after).splitlines()
    assert table[0].endswith("AP   hazard   missed")
    model = next(line for line in table if line.startswith("all             model"))
    assert f"{after['hazards']['auroc']:9.3f}" in model


def test_two_models_in_one_pass_have_their_own_hazard_figures():
    gt, hazards = _scene(0, 12, 10)
    frames = [_frame(0, gt, np.where(gt == 1, 0.8, 0.2), hazards)]
    both = evaluate_models({"a": "a", "b": "b"}, frames, _config())
    assert both["a"]["hazards"] == both["b"]["hazards"]
    assert both["a"]["position_prior"]["hazards"] == both["b"]["position_prior"]["hazards"]


def test_the_window_is_grown_by_the_boxs_larger_side_and_clipped_at_the_image_border():
    gt = np.ones((H, W), np.uint8)
    hazards = np.zeros((H, W), np.uint16)
    hazards[0:4, 30:40] = 7  # a 4 x 10 hazard in the top right corner
    hazards[14:20, 8:11] = 2  # a 6 x 3 one inside
    gt[hazards > 0] = 0
    views = {v.number: v for v in hazard_views(gt, hazards, min_pixels=1, window=1.0)}
    assert (views[7].rows, views[7].cols) == (slice(0, 14), slice(20, W))  # 10 px, clipped
    assert (views[2].rows, views[2].cols) == (slice(6, H), slice(0, 19))  # at least 8 px
    assert views[7].hazard.sum() == 40 and views[7].traversable.sum() == 14 * 20 - 40
    wide = {v.number: v for v in hazard_views(gt, hazards, min_pixels=1, window=2.5)}
    assert (wide[7].rows, wide[7].cols) == (slice(0, H), slice(5, W))  # 25 px


def test_hazards_with_fewer_valid_pixels_than_the_minimum_are_dropped():
    gt = np.ones((H, W), np.uint8)
    hazards = np.zeros((H, W), np.uint16)
    hazards[2:6, 2:7] = 1  # 20 pixels, 5 of them in the ignore band: 15 valid
    hazards[10:14, 20:25] = 2  # 20 valid pixels
    hazards[18:21, 30:36] = 3  # 18
    gt[hazards > 0] = 0
    gt[2] = IGNORE
    kept = [v.number for v in hazard_views(gt, hazards, min_pixels=20, window=1.0)]
    assert kept == [2]
    assert [v.number for v in hazard_views(gt, hazards, 15, 1.0)] == [1, 2, 3]
    frames = [_frame(0, gt, np.where(gt == 1, 0.8, 0.2), hazards)]
    assert evaluate_model("m", frames, _config())["hazards"]["views"] == 1
    assert evaluate_model("m", frames, _config(hazard_min_pixels=15))["hazards"]["views"] == 3


def test_past_the_stored_views_the_priors_score_a_sample_and_the_model_every_view():
    figures = HazardFigures(20, 1.0, stored_views=3)
    for i in range(10):
        gt, hazards = _scene(i, 10 + i % 5, 3 + 3 * i, number=i + 1)
        figures.add(None, np.where(gt == 1, 0.8, 0.2), gt, hazards)
    assert figures.figures(None, 0.5)["views"] == 10
    sample = figures.prior_figures(None, lambda shape: np.zeros(shape), 0.5)
    assert sample["views"] == 3 and sample["auroc"] == 0.5 and sample["flagged_share"] == 1.0


def test_the_report_tables_gain_the_hazard_auroc_and_missed_share_where_hazards_exist():
    figures = {"auroc": 0.9, "within_row_auroc": 0.8, "position_free_auroc": 0.7, "maxf": 0.6,
               "ap": 0.5, "pre": 0.4, "rec": 0.3, "fpr": 0.2, "fnr": 0.1}
    hazards = {"auroc": 0.75, "missed_share": 0.25}

    def report(with_hazards: bool) -> dict:
        level = {**figures, **({"hazards": hazards} if with_hazards else {})}
        by = {"all": level, "unpaved": level}
        return {
            "spec": "synthetic:unpaved", "eval": {"source": "s", "stride": 1},
            "budget_minutes": None, "max_epochs": 1, "conditions": ["unpaved"],
            "rows": {"ours": {"title": "Ours", "table": "main", "paper": None,
                              "conditions": by}},
            "references": {"row_prior": {"title": "Row prior", "rows": ["ours"],
                                         "conditions": {"all": figures, "unpaved": figures}}},
            "other_data": {},
        }

    plain, marked = markdown(report(False)), markdown(report(True))
    assert "hazard" not in plain
    methods = [line for line in marked.split("## Methods")[1].split("## Ablations")[0]
               .splitlines() if line.startswith("|")]
    assert "unpaved AUROC / within-row / position-free / MaxF / AP / hazard AUROC / missed" in (
        methods[0])
    assert "| all hazard AUROC | all missed | paper" in methods[0]
    assert len({line.count("|") for line in methods}) == 1
    assert "0.500 / 0.750 / 0.250 |" in methods[2] and "| 0.750 | 0.250 | – |" in methods[2]
    assert "0.500 / – / – |" in methods[3]  # the row prior: no hazard figure in this report
    ablations = [line for line in marked.split("## Ablations")[1].splitlines()
                 if line.startswith("|")]
    assert "| AP | hazard AUROC | missed | paper AUROC |" in ablations[0]
    assert ablations[2].endswith("| 0.500 | 0.750 | 0.250 | – |")
