"""The paper's two tables on the synthetic world: methods against each other per condition,
and the ablation of every part, with the paper's published figures beside ours.

Every cell is cached in the report folder, so an interrupted report resumes and a long one
can be finished over several runs:

    DIR/labels/VARIANT/      a label set (done when its summary.json exists)
    DIR/models/ROW/          a trained model (done when train_summary.json exists; a
                             checkpoint without it resumes)
    DIR/cells/ROW.json       the row's evaluation on the held-out frames, per condition
    DIR/report.md, report.json, grid_CONDITION.png
    DIR/plan.json            the spec and settings the cells were made with; a run with
                             other ones is refused rather than mixed in

One model per row is trained on labels from every preset of the spec (as the paper trains
one model on all its conditions) and evaluated per preset on another seed of the world.
Every table has the within-row and position-free AUROC beside the AUROC, and three scores
of position alone beside the rows: the row prior, the 2-D position prior fitted on the
held-out frames, and the label-position prior of each label set the rows learned from (the
supervised bound's are its ground-truth masks); each scores 0.5 position-free. Where the
held-out frames carry hazards, the tables add the hazard AUROC and the missed share
(``eval/hazards.py``) of every row and prior. Cells are
scored in one pass over the frames per label set, since a pass takes one label set. A cell
cached before the position-free AUROC is scored again; one missing an older figure shows
"–" there.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from online_trav.config import Config
from online_trav.eval.evaluate import LABEL_PRIOR, POSITION_PRIOR, evaluate_models, picked
from online_trav.experiments.report_output import markdown, write_grids
from online_trav.experiments.report_plan import (
    ALL,
    MAIN_KEYS,
    SHORT_KEYS,
    ReportPlan,
    Row,
    check_plan,
    eval_spec,
)
from online_trav.experiments.training_labels import label_masks_of
from online_trav.files import read_json, write_json
from online_trav.labeling.run import label_source
from online_trav.labelset import LabelSet
from online_trav.learning.offline import CHECKPOINT_NAME, train_offline
from online_trav.sources import open_source, parse_spec

SUMMARY_NAME = "train_summary.json"
NEWEST_FIGURE = "position_free_auroc"
"""A cell without it was made before the position-free AUROC and its priors: made again."""
LabelSource = tuple[str, bool]
"""What a model learned from: its label set, and whether from its ground truth instead."""


def _label_source(train: dict) -> LabelSource | None:
    return (train["labels"], bool(train.get("supervised"))) if train.get("labels") else None


def _learned_masks(source: LabelSource | None) -> Iterator[np.ndarray] | None:
    """The masks of the label-position prior: the set's PU labels, or its ground truth for
    the supervised bound, which learned from that."""
    if source is None:
        return None
    labels, supervised = source
    if not supervised:
        return label_masks_of(labels)
    truth = LabelSet(labels)
    return (m for m in map(truth.gt, range(len(truth))) if m is not None)


def _score_missing(
    paths: dict[str, Path], trained: dict, frames, config: Config, computed: list[str]
) -> dict[str, dict]:
    """Every row's evaluation: read from its cell, or (for rows whose cell is missing or
    predates the position-free AUROC) made in one pass over ``frames()`` per label set the
    rows learned from, and written there."""
    by_source: dict[LabelSource | None, dict[str, str]] = {}
    for name, path in paths.items():
        cell = _read(path)
        if cell is None or NEWEST_FIGURE not in cell:
            source = _label_source(trained[name])
            by_source.setdefault(source, {})[name] = trained[name]["checkpoint"]
    for source, missing in by_source.items():
        scored = evaluate_models(missing, frames(), config, _learned_masks(source))
        for name, result in scored.items():
            write_json(paths[name], result)
            computed.append(f"cells/{paths[name].stem}")
    return {name: _read(path) for name, path in paths.items()}


def _read(path: Path) -> dict | None:
    return read_json(path) if path.is_file() else None


def _labels(plan: ReportPlan, row: Row, log: list[str]) -> Path:
    out = plan.out / "labels" / row.label_variant
    if not (out / "summary.json").is_file():
        config = plan.configure(row.labeling)
        label_source(open_source(plan.spec, config), config, out)
        log.append(f"labels/{row.label_variant}")
    return out


def _train(plan: ReportPlan, row: Row, labels: Path, log: list[str]) -> dict:
    out = plan.out / "models" / row.name
    done = _read(out / SUMMARY_NAME)
    if done is None:
        resume = (out / CHECKPOINT_NAME).is_file()
        done = train_offline(labels, plan.configure(row.model), out, resume, None, row.supervised)
        write_json(out / SUMMARY_NAME, done)
        log.append(f"models/{row.name}")
    return done


def run_report(plan: ReportPlan) -> dict:
    """Compute what is missing, then write report.md, report.json and the grids; returns
    report.json's content plus ``computed`` (the cells this run made)."""
    check_plan(plan)
    computed: list[str] = []
    trained = {}
    for row in plan.rows:
        trained[row.name] = _train(plan, row, _labels(plan, row, computed), computed)
    cells_dir = plan.out / "cells"
    cells_dir.mkdir(parents=True, exist_ok=True)
    presets = list(open_source(plan.spec, plan.config).schedule.presets)
    hazards = parse_spec(plan.spec)[2].get("hazards")
    spec = eval_spec(presets, plan.eval_frames, plan.eval_seed, hazards)
    cells = _score_missing(
        {r.name: cells_dir / f"{r.name}.json" for r in plan.rows},
        trained,
        lambda: open_source(spec, plan.config, stride=plan.eval_stride),
        plan.config,
        computed,
    )
    other = _score_elsewhere(plan, trained, computed)
    report = {
        "spec": plan.spec,
        "eval": {"source": spec, "stride": plan.eval_stride},
        "conditions": presets,
        "budget_minutes": plan.config.train.max_minutes,
        "max_epochs": plan.config.train.epochs,
        "rows": {
            r.name: {"title": r.title, "table": r.table, "paper": r.paper,
                     "train": trained[r.name], "conditions": _by_condition(cells[r.name])}
            for r in plan.rows
        },
        "row_prior": _by_condition(cells[plan.rows[0].name], "reference"),
        "references": _references(cells, trained),
        "other_data": other,
    }
    write_json(plan.out / "report.json", report)
    (plan.out / "report.md").write_text(markdown(report))
    report["grids"] = write_grids(plan, trained)
    return {**report, "computed": computed}


def _slug(spec: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in spec).strip("_")


def _score_elsewhere(plan: ReportPlan, trained: dict, computed: list[str]) -> dict:
    """{source: {row or 'row_prior': metrics}} of the main-table rows on ``plan.also``."""
    rows = [r for r in plan.rows if r.table == "main"]
    out = {}
    for spec in plan.also:
        paths = {r.name: plan.out / "cells" / f"{r.name}.{_slug(spec)}.json" for r in rows}
        results = _score_missing(
            paths, trained, lambda spec=spec: open_source(spec, plan.config), plan.config,
            computed,
        )
        out[spec] = {name: picked(r, SHORT_KEYS) for name, r in results.items()}
        for key, ref in _references(results, trained).items():
            out[spec][key] = picked(ref["conditions"][ALL], SHORT_KEYS)
    return out


def _by_condition(cell: dict, prior: str | None = None) -> dict[str, dict]:
    """{condition or 'all': metrics} of one evaluation, or of its ``prior`` (``reference``,
    the row prior, or POSITION_PRIOR or LABEL_PRIOR); a figure the cell predates is None."""
    levels = {ALL: cell, **cell.get("conditions", {})}
    pick = (lambda m: m.get(prior) or {}) if prior else (lambda m: m)
    return {name: picked(pick(m), MAIN_KEYS) for name, m in levels.items()}


def _references(cells: dict[str, dict], trained: dict) -> dict[str, dict]:
    """{key: {title, rows, conditions}} of the scores of position alone beside ``cells``
    (row name: evaluation): the row and 2-D position priors, the same in every cell as they
    see only the frames, then the label-position prior of each label set a row learned
    from; ``rows`` are the rows each stands beside (a table shows those of its rows)."""
    first = next(iter(cells.values()))
    refs = {
        key: {"title": title, "rows": list(cells), "conditions": _by_condition(first, prior)}
        for key, title, prior in (("row_prior", "Row prior", "reference"),
                                  (POSITION_PRIOR, "2-D position prior", POSITION_PRIOR))
        if prior in first
    }
    for name, cell in cells.items():
        source = _label_source(trained[name])
        if source is None or LABEL_PRIOR not in cell:
            continue
        key, title = _label_prior_name(source)
        refs.setdefault(
            key, {"title": title, "rows": [], "conditions": _by_condition(cell, LABEL_PRIOR)}
        )["rows"].append(name)
    return refs


def _label_prior_name(source: LabelSource) -> tuple[str, str]:
    """The key and title of a label set's label-position prior."""
    labels, supervised = source
    variant = Path(labels).name
    if supervised:
        return f"{LABEL_PRIOR}.{variant}.gt", f"Label-position prior of labels/{variant} gt"
    return f"{LABEL_PRIOR}.{variant}", f"Label-position prior of labels/{variant}"

