"""Several online runs and offline checkpoints on the same frames: per condition segment,
each run's prequential figures (scored before training on them), and every model's final
weights scored on the frames, beside three scores of position alone (the row prior, the
2-D position prior fitted on the frames, the label-position prior); each with its
within-row and position-free AUROC, since a model that knows only where drivable ground
usually lies beats plain AUROC's references without seeing the image. Where the frames
carry hazards, the final weights and the priors have the hazard figure too (hazard AUROC
and missed share in the table, all of ``eval/hazards.py``'s figures in summary.json).

A run is a folder of ``online-trav stream``: its prequential figures come from its
summary.json, its final weights from its online checkpoint (a ``--no-learn --init`` run
has none: its init checkpoint stands in). A checkpoint is any file ``online-trav eval``
takes.

Every model is scored in one pass, so one label set makes the label-position prior: the
labels given, else those of the first scorer whose labels can be found (a run's replay
memory, a checkpoint's label set). Each online run's memory differs, but runs on one
source label the same frames with the same labeler, so their maps should differ little;
``label_prior_labels`` says whose it is, and ``--labels`` picks another.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from online_trav.config import Config
from online_trav.eval.evaluate import HAZARDS, LABEL_PRIOR, POSITION_PRIOR, evaluate_models, picked
from online_trav.eval.evaluate import REFERENCE as REFERENCE_MODEL
from online_trav.eval.position_free import POSITION_ONLY
from online_trav.experiments.training_labels import label_masks_of, training_label_masks
from online_trav.files import read_json
from online_trav.frames import Frame
from online_trav.online.run_folder import CHECKPOINT_NAME

HEADERS = {
    "auroc": "AUROC",
    "within_row_auroc": "in-row",
    "position_free_auroc": "pos-free",
    "maxf": "MaxF",
    "ap": "AP",
}
"""The figures of every table and summary.json, with their column headers."""
TABLE_KEYS = tuple(HEADERS)
HAZARD_HEADERS = {"auroc": "hazard", "missed_share": "missed"}
"""The figures of a scorer's ``hazards`` a final-weights table adds where the frames carried
hazards: the hazard AUROC and the share of hazards it would drive into."""
REFERENCE = "row prior"
PRIORS = {"reference": REFERENCE, POSITION_PRIOR: "position prior", LABEL_PRIOR: "label prior"}
"""An evaluation's scores of position alone, by the names they have in the table."""


def scorer_names(runs: list[Path], checkpoints: list[Path]) -> dict[str, tuple[str, Path]]:
    """{name: (kind, path)}: a run is named by its folder, a checkpoint by its folder (or
    file stem when that is taken); repeated names get a numeric suffix."""
    named: dict[str, tuple[str, Path]] = {}
    for kind, paths in (("run", runs), ("checkpoint", checkpoints)):
        for path in paths:
            base = path.name if kind == "run" else path.parent.name or path.stem
            name, n = base, 1
            while name in named:
                n += 1
                name = f"{base}-{n}"
            named[name] = (kind, Path(path))
    return named


def _run_summary(run: Path) -> dict:
    path = run / "summary.json"
    if not path.is_file():
        raise FileNotFoundError(f"run {run} has no summary.json (is it a stream run folder?)")
    return read_json(path)


def _final_weights(run: Path, summary: dict) -> Path | None:
    """The checkpoint of a run's final scoring weights, or its init for a frozen run."""
    if (run / CHECKPOINT_NAME).is_file():
        return run / CHECKPOINT_NAME
    return Path(summary["init"]) if summary.get("init") else None


def _segments(summary: dict) -> list[dict]:
    """One row per condition segment: tail figures, recovery, stability."""
    rows = []
    for seg in (summary.get("prequential") or {}).get("segments", []):
        tail = seg.get("tail", {})
        rows.append(
            {
                "segment": f"{seg['condition']}@{seg['start']}",
                "condition": seg["condition"],
                **{k: tail.get(k) for k in TABLE_KEYS},
                "reference": {k: (tail.get("reference") or {}).get(k) for k in TABLE_KEYS},
                "best_tail_auroc": seg.get("best_tail_auroc"),
                "best_tail_within_row_auroc": seg.get("best_tail_within_row_auroc"),
                "recovery_frames": seg.get("recovery_frames"),
                "recovery_to_tail_frames": seg.get("recovery_to_tail_frames"),
                "recovery_within_row_frames": seg.get("recovery_within_row_frames"),
            }
        )
    return rows


def label_prior_source(
    named: dict[str, tuple[str, Path]], labels: Path | None = None
) -> tuple[Path, Iterator[np.ndarray]] | None:
    """Where the label-position prior's masks come from, and the masks: ``labels`` (an
    error when none are found there), else the first scorer with labels; None if none has."""
    if labels is not None:
        return labels, label_masks_of(labels)
    for _, path in named.values():
        masks = training_label_masks(path)
        if masks is not None:
            return path, masks
    return None


def compare_runs(
    runs: list[Path],
    checkpoints: list[Path],
    frames: Iterable[Frame] | None,
    config: Config,
    labels: Path | None = None,
) -> dict:
    """The comparison as a dict (see the module docstring); ``frames=None`` skips scoring
    the final weights and reports the prequential figures alone; ``labels`` (a label set,
    stream run or training run) makes the label-position prior."""
    if not runs and not checkpoints:
        raise ValueError("compare needs at least one --online RUN or --offline CHECKPOINT")
    named = scorer_names(runs, checkpoints)
    weights: dict[str, Path] = {}
    segments: dict[str, list[dict]] = {}
    for name, (kind, path) in named.items():
        if kind == "checkpoint":
            weights[name] = path
            continue
        summary = _run_summary(path)
        segments[name] = _segments(summary)
        final = _final_weights(path, summary)
        if final is not None:
            weights[name] = final
    scorers = {name: {"kind": kind, "path": str(path)} for name, (kind, path) in named.items()}
    result: dict = {"scorers": scorers, "prequential_segments": segments}
    if frames is not None and weights:
        source = label_prior_source(named, labels)
        masks = source[1] if source is not None else None
        scored = evaluate_models(weights, frames, config, label_masks=masks)
        result["final_weights"] = {name: str(path) for name, path in weights.items()}
        result["label_prior_labels"] = str(source[0]) if source is not None else None
        result["frames"] = next(iter(scored.values()))["frames"]
        result["conditions"] = _per_condition(scored)
    return result


def _per_condition(scored: dict[str, dict]) -> dict[str, dict]:
    """{condition (and "all"): {scorer: metrics, "row prior": metrics, "position prior":
    metrics, "label prior": metrics}}: the priors score the same pixels for every model,
    so the first model's are everyone's (a prior the evaluation left out is absent)."""
    first = next(iter(scored.values()))
    table: dict[str, dict] = {}
    for condition in ["all", *first.get("conditions", {})]:
        row = {}
        for name, res in scored.items():
            group = res if condition == "all" else res["conditions"][condition]
            row[name] = picked(group, TABLE_KEYS)
        group = first if condition == "all" else first["conditions"][condition]
        for key, title in PRIORS.items():
            if key in group:
                row[title] = picked(group[key], TABLE_KEYS)
        table[condition] = row
    return table


def _cell(value) -> str:
    if value is None:
        return f"{'-':>9}"
    return f"{value:9.3f}" if isinstance(value, float) else f"{value:>9}"


def format_table(result: dict) -> str:
    """The per-segment prequential table, then the final weights per condition."""
    lines = []
    if result["prequential_segments"]:
        lines.append(
            "prequential, last frames of each segment (tail); frames to recover to the tail"
            " level (AUROC, and within rows over the short window)"
        )
        header = (*HEADERS.values(), "best100", "in-row100", "recover", "rec-row", "prior")
        lines.append(f"{'segment':<16}{'run':<18}" + "".join(f"{h:>9}" for h in header))
        by_segment: dict[str, list[tuple[str, dict]]] = {}
        for name, rows in result["prequential_segments"].items():
            for row in rows:
                by_segment.setdefault(row["segment"], []).append((name, row))
        for segment, rows in by_segment.items():
            for name, row in rows:
                values = [row[k] for k in TABLE_KEYS]
                values += [row["best_tail_auroc"], row["best_tail_within_row_auroc"]]
                values.append(row["recovery_to_tail_frames"])
                values.append(row["recovery_within_row_frames"])
                values.append(row["reference"]["auroc"])
                lines.append(f"{segment:<16}{name:<18}" + "".join(_cell(v) for v in values))
    if "conditions" in result:
        lines.append("")
        lines.append(f"final weights on {result['frames']} frames")
        lines += _final_table(result["conditions"])
        where = result.get("label_prior_labels")
        lines.append(f"label prior: the labels of {where or '- (none found)'}")
    return "\n".join(lines)


def format_evaluation(result: dict, reference: str = "reference model") -> str:
    """An ``evaluate_model`` result as the final-weights table: the model, the reference
    checkpoint where one was scored (named ``reference``), and the priors, overall and per
    condition."""
    scored = {"model": result}
    if REFERENCE_MODEL in result:
        levels = result.get("conditions", {})
        scored[reference] = {
            **result[REFERENCE_MODEL],
            "conditions": {c: m[REFERENCE_MODEL] for c, m in levels.items()},
        }
    return "\n".join(_final_table(_per_condition(scored)))


def _final_table(conditions: dict[str, dict]) -> list[str]:
    """The final weights per condition: every scorer, then the priors (pos-free 0.5); the
    hazard figures where the frames had hazards."""
    hazards = any(HAZARDS in m for row in conditions.values() for m in row.values())
    headers = [*HEADERS.values(), *(HAZARD_HEADERS.values() if hazards else ())]
    lines = [f"{'condition':<16}{'scorer':<18}" + "".join(f"{h:>9}" for h in headers)]
    for condition, row in conditions.items():
        for name, metrics in row.items():
            values = [metrics.get(k) for k in TABLE_KEYS]
            if hazards:
                values += [(metrics.get(HAZARDS) or {}).get(k) for k in HAZARD_HEADERS]
            lines.append(f"{condition:<16}{name:<18}" + "".join(_cell(v) for v in values))
    return lines


def _panels(result: dict) -> list[tuple[str, list[str], dict[str, dict], str]]:
    """(title, groups, {name: {group: height}}, figure key) of each panel: prequential tail
    AUROC per segment; final weights' AUROC per condition, priors included; their
    position-free AUROC, where every prior sits on the 0.5 line and so gets no bar."""
    panels = []
    if result["prequential_segments"]:
        runs = result["prequential_segments"]
        segments = [row["segment"] for row in next(iter(runs.values()))]
        bars = {name: {row["segment"]: row["auroc"] for row in rows} for name, rows in runs.items()}
        first = next(iter(runs.values()))
        bars[REFERENCE] = {row["segment"]: row["reference"]["auroc"] for row in first}
        panels.append(("prequential tail AUROC per segment", segments, bars, "auroc"))
    if "conditions" in result:
        table = result["conditions"]
        conditions = list(table)
        names = list(next(iter(table.values())))
        for key, title in (("auroc", "AUROC"), ("position_free_auroc", "position-free AUROC")):
            shown = [n for n in names if key == "auroc" or n not in PRIORS.values()]
            bars = {n: {c: table[c][n].get(key) for c in conditions} for n in shown}
            panels.append((f"final weights: {title} per condition", conditions, bars, key))
    return panels


def plot_comparison(result: dict, path: Path) -> None:
    """Grouped bars per segment (prequential tail AUROC) and per condition (final weights'
    AUROC and position-free AUROC, with the 0.5 of any score of position alone)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = _panels(result)
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 4 * len(panels)), squeeze=False)
    for ax, (title, groups, bars, key) in zip(axes[:, 0], panels, strict=True):
        width = 0.8 / len(bars)
        for i, (name, values) in enumerate(bars.items()):
            heights = [values.get(g) or 0 for g in groups]
            ax.bar(np.arange(len(groups)) + i * width, heights, width, label=name)
        if key == "position_free_auroc":
            ax.axhline(POSITION_ONLY, color="k", linestyle="--", label="any position prior")
        ax.set_xticks(np.arange(len(groups)) + 0.4 - width / 2, groups)
        low = 0.0 if key == "position_free_auroc" else 0.3  # position-free can fall below
        ax.set(ylabel=HEADERS[key], ylim=(low, 1.0), title=title)
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
