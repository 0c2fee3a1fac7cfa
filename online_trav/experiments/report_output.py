"""A report's outputs for people: the tables in the paper's layout, and per condition a grid
of one frame's image, labels and every main-table row's score map."""

from __future__ import annotations

import cv2
import numpy as np

from online_trav.eval.evaluate import HAZARDS
from online_trav.eval.score_images import mask_image, score_image, titled
from online_trav.experiments.report_plan import (
    ALL,
    HAZARD_KEYS,
    HEADERS,
    MAIN_KEYS,
    PAPER_KEYS,
    SHORT_KEYS,
    ReportPlan,
)
from online_trav.labelset import LabelSet
from online_trav.learning.checkpoint import load_model


def _fmt(value: float | None) -> str:
    return "–" if value is None else f"{value:.3f}"


def _with_hazards(report: dict) -> bool:
    """Whether any row or reference has the hazard figure (its held-out frames had hazards)."""
    levels = [*report["rows"].values(), *report["references"].values()]
    return any(HAZARDS in m for level in levels for m in level["conditions"].values())


def _hazard_figures(metrics: dict, shown: bool) -> list[str]:
    """The hazard AUROC and missed share of one scorer at one level ("–" where that level had
    no hazards), or nothing where the report has no hazards at all."""
    return [_fmt((metrics.get(HAZARDS) or {}).get(k)) for k in HAZARD_KEYS] if shown else []


def markdown(report: dict) -> str:
    """The two tables in the paper's layout, the paper's figures beside ours."""
    budget = report["budget_minutes"]
    lines = [
        "# The paper's tables on the synthetic world",
        "",
        f"Trained on `{report['spec']}` (one model per row, every condition's labels), "
        f"evaluated on `{report['eval']['source']}` stride {report['eval']['stride']}. "
        f"Training budget per cell: {budget if budget is not None else 'none'} min "
        f"(at most {report['max_epochs']} epochs).",
        "",
        "Position-free: the AUROC over (traversable, not traversable) pairs at one pixel"
        " location in two frames; any score of position alone gets 0.5, so the three priors"
        " (row, 2-D position fitted on the held-out frames, label position: how often each"
        " pixel is a positive in the labels a row learned from) score 0.5 there. A row that"
        " does not beat them on every figure has learned nothing an image is needed for.",
        *(["", "Hazard AUROC: each hazard on the route against the traversable ground around"
           " it, which no score of position alone can tell apart; missed: the share of"
           " hazards whose median score is above the scorer's MaxF threshold (it would"
           " drive into them)."] if _with_hazards(report) else []),
        *_methods_table(report),
        *_ablations_table(report),
    ]
    if report["other_data"]:
        lines += _real_data_table(report)
    return "\n".join(lines) + "\n"


def _references_of(report: dict, table: set[str]) -> list[dict]:
    """The references that stand beside a table of these rows: the row and 2-D position
    priors, and the label-position prior of each label set the rows learned from."""
    return [ref for ref in report["references"].values() if table & set(ref["rows"])]


def _short_header() -> str:
    return " / ".join(HEADERS[k] for k in SHORT_KEYS)


def _methods_table(report: dict) -> list[str]:
    conditions = report["conditions"]
    hazards = _with_hazards(report)
    per_header = _short_header() + "".join(f" / {h}" for h in HAZARD_KEYS.values() if hazards)
    overall_headers = [f"all {HEADERS[k]}" if k in SHORT_KEYS else HEADERS[k] for k in MAIN_KEYS]
    overall_headers += [f"all {h}" for h in HAZARD_KEYS.values() if hazards]
    lines = [
        "",
        "## Methods",
        "",
        "| method | " + " | ".join(f"{c} {per_header}" for c in conditions)
        + " | " + " | ".join(overall_headers)
        + f" | paper {' / '.join(HEADERS[k] for k in PAPER_KEYS)} |",
        "|---|" + "---|" * (len(conditions) + len(overall_headers) + 1),
    ]

    def line(title: str, by: dict, paper: dict | None) -> str:
        per = [" / ".join([_fmt(by[c][k]) for k in SHORT_KEYS] + _hazard_figures(by[c], hazards))
               for c in conditions]
        overall = [_fmt(by[ALL][k]) for k in MAIN_KEYS] + _hazard_figures(by[ALL], hazards)
        published = " / ".join(_fmt((paper or {}).get(k)) for k in PAPER_KEYS) if paper else "–"
        return f"| {title} | " + " | ".join(per + overall) + f" | {published} |"

    main = {name: row for name, row in report["rows"].items() if row["table"] == "main"}
    lines += [line(row["title"], row["conditions"], row["paper"]) for row in main.values()]
    lines += [line(f"{ref['title']} (reference)", ref["conditions"], None)
              for ref in _references_of(report, set(main))]
    return lines


def _ablations_table(report: dict) -> list[str]:
    hazards = _with_hazards(report)
    headers = [HEADERS[k] for k in SHORT_KEYS] + [h for h in HAZARD_KEYS.values() if hazards]
    lines = [
        "",
        "## Ablations (all conditions)",
        "",
        "| variant | " + " | ".join(headers) + " | paper AUROC |",
        "|---|" + "---|" * (len(headers) + 1),
    ]

    def line(title: str, by: dict, paper: float | None) -> str:
        figures = " | ".join([_fmt(by[k]) for k in SHORT_KEYS] + _hazard_figures(by, hazards))
        return f"| {title} | {figures} | {_fmt(paper)} |"

    shown = {name: row for name, row in report["rows"].items()
             if row["table"] == "ablation" or row["title"] == "Ours"}
    lines += [line(row["title"], row["conditions"][ALL], (row["paper"] or {}).get("auroc"))
              for row in shown.values()]
    lines += [line(f"{ref['title']} (reference)", ref["conditions"][ALL], None)
              for ref in _references_of(report, set(shown))]
    return lines


def _title(report: dict, name: str) -> str:
    """A real-data column's title: a row's, or a reference's."""
    if name in report["rows"]:
        return report["rows"][name]["title"]
    return report["references"].get(name, {}).get("title", name)


def _real_data_table(report: dict) -> list[str]:
    other_data = report["other_data"]
    columns = next(iter(other_data.values()))
    lines = [
        "",
        "## Real data (models trained on the synthetic world)",
        "",
        "| source | " + " | ".join(_title(report, n) for n in columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    for spec, by in other_data.items():
        lines.append(f"| `{spec}` | " + " | ".join(
            " / ".join(_fmt(m[k]) for k in SHORT_KEYS) for m in by.values()) + " |")
    lines += [
        "",
        f"Each cell: {_short_header()}. The paper on RELLIS-3D (trained there), AUROC / "
        "MaxF / AP: Ours 0.904 / 0.862 / 0.916, Real-NVP 0.563 / 0.700 / 0.571, "
        "AE 0.735 / 0.744 / 0.708.",
    ]
    return lines


def write_grids(plan: ReportPlan, trained: dict[str, dict]) -> list[str]:
    """Per condition, the middle labeled frame of the base label set: image, PU label,
    ground truth, then every main-table row's score map. Returns the files written."""
    labels = LabelSet(plan.out / "labels" / "base")
    models = {r.title: load_model(trained[r.name]["checkpoint"])[0]
              for r in plan.rows if r.table == "main"}
    by_condition: dict[str, list[int]] = {}
    for i, name in enumerate(labels.names):
        condition = labels.entries.get(name, {}).get("condition") or ALL
        by_condition.setdefault(condition, []).append(i)
    written = []
    for condition, indices in by_condition.items():
        i = indices[len(indices) // 2]
        frame = labels.frame(i)
        tiles = [titled(frame.image, f"{condition} frame {frame.index}"),
                 titled(mask_image(labels.label(i)), "PU label")]
        if frame.gt_mask is not None:
            tiles.append(titled(mask_image(frame.gt_mask), "ground truth"))
        tiles += [titled(score_image(m.score(frame.image)[0].numpy()), title)
                  for title, m in models.items()]
        path = plan.out / f"grid_{condition}.png"
        cv2.imwrite(str(path), np.concatenate(tiles, axis=0)[..., ::-1])
        written.append(str(path))
    return written

