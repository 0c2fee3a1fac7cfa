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
Every table has the within-row AUROC beside the AUROC (the row prior's is 0.5); cells cached
before it was measured show "–" there.
"""

from __future__ import annotations

from pathlib import Path

from online_trav.config import Config
from online_trav.eval.evaluate import evaluate_models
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
from online_trav.files import read_json, write_json
from online_trav.labeling.run import label_source
from online_trav.learning.offline import CHECKPOINT_NAME, train_offline
from online_trav.sources import open_source

SUMMARY_NAME = "train_summary.json"


def _score_missing(
    paths: dict[str, Path], trained: dict, frames, config: Config, computed: list[str]
) -> dict[str, dict]:
    """Every row's evaluation: read from its cell, or (for rows whose cell is missing) made
    in one pass over ``frames()`` and written there."""
    missing = {n: trained[n]["checkpoint"] for n, path in paths.items() if not path.is_file()}
    if missing:
        for name, result in evaluate_models(missing, frames(), config).items():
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
    spec = eval_spec(presets, plan.eval_frames, plan.eval_seed)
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
        "row_prior": _by_condition(cells[plan.rows[0].name], prior=True),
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
        out[spec] = {name: {k: r.get(k) for k in SHORT_KEYS} for name, r in results.items()}
        prior = results[rows[0].name]["reference"]
        out[spec]["row_prior"] = {k: prior.get(k) for k in SHORT_KEYS}
    return out


def _by_condition(cell: dict, prior: bool = False) -> dict[str, dict]:
    """{condition or 'all': metrics} of one evaluation (the row prior's with ``prior``); a
    figure the cell predates is None."""
    pick = (lambda m: m["reference"]) if prior else (lambda m: m)
    out = {ALL: {k: pick(cell).get(k) for k in MAIN_KEYS}}
    for name, metrics in cell.get("conditions", {}).items():
        out[name] = {k: pick(metrics).get(k) for k in MAIN_KEYS}
    return out

