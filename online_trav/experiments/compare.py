"""Several online runs and offline checkpoints on the same frames: per condition segment,
each run's prequential figures (scored before training on them), and every model's final
weights scored on the frames, beside the row prior; each with its within-row AUROC.

A run is a folder of ``online-trav stream``: its prequential figures come from its
summary.json, its final weights from its online checkpoint (a ``--no-learn --init`` run
has none: its init checkpoint stands in). A checkpoint is any file ``online-trav eval``
takes.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from online_trav.config import Config
from online_trav.eval.evaluate import evaluate_models
from online_trav.files import read_json
from online_trav.frames import Frame
from online_trav.online.run_folder import CHECKPOINT_NAME

HEADERS = {"auroc": "AUROC", "within_row_auroc": "in-row", "maxf": "MaxF", "ap": "AP"}
"""The figures of every table and summary.json, with their column headers."""
TABLE_KEYS = tuple(HEADERS)
REFERENCE = "row prior"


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


def compare_runs(
    runs: list[Path],
    checkpoints: list[Path],
    frames: Iterable[Frame] | None,
    config: Config,
) -> dict:
    """The comparison as a dict (see the module docstring); ``frames=None`` skips scoring
    the final weights and reports the prequential figures alone."""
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
        scored = evaluate_models(weights, frames, config)
        result["final_weights"] = {name: str(path) for name, path in weights.items()}
        result["frames"] = next(iter(scored.values()))["frames"]
        result["conditions"] = _per_condition(scored)
    return result


def _per_condition(scored: dict[str, dict]) -> dict[str, dict]:
    """{condition (and "all"): {scorer: metrics, "row prior": metrics}}."""
    first = next(iter(scored.values()))
    table: dict[str, dict] = {}
    for condition in ["all", *first.get("conditions", {})]:
        row = {}
        for name, res in scored.items():
            group = res if condition == "all" else res["conditions"][condition]
            row[name] = {k: group[k] for k in TABLE_KEYS}
        group = first if condition == "all" else first["conditions"][condition]
        row[REFERENCE] = {k: group["reference"][k] for k in TABLE_KEYS}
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
        header = "".join(f"{h:>9}" for h in HEADERS.values())
        lines.append(f"{'condition':<16}{'scorer':<18}{header}")
        for condition, row in result["conditions"].items():
            for name, metrics in row.items():
                values = "".join(_cell(metrics[k]) for k in TABLE_KEYS)
                lines.append(f"{condition:<16}{name:<18}{values}")
    return "\n".join(lines)


def plot_comparison(result: dict, path: Path) -> None:
    """Grouped AUROC bars per segment (prequential tail) and per condition (final weights)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    panels = []
    if result["prequential_segments"]:
        runs = result["prequential_segments"]
        segments = [row["segment"] for row in next(iter(runs.values()))]
        bars = {name: {row["segment"]: row["auroc"] for row in rows} for name, rows in runs.items()}
        first = next(iter(runs.values()))
        bars[REFERENCE] = {row["segment"]: row["reference"]["auroc"] for row in first}
        panels.append(("prequential tail AUROC per segment", segments, bars))
    if "conditions" in result:
        conditions = list(result["conditions"])
        names = list(next(iter(result["conditions"].values())))
        bars = {n: {c: result["conditions"][c][n]["auroc"] for c in conditions} for n in names}
        panels.append(("final weights: AUROC per condition", conditions, bars))
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 4 * len(panels)), squeeze=False)
    for ax, (title, groups, bars) in zip(axes[:, 0], panels, strict=True):
        width = 0.8 / len(bars)
        for i, (name, values) in enumerate(bars.items()):
            heights = [values.get(g) or 0 for g in groups]
            ax.bar(np.arange(len(groups)) + i * width, heights, width, label=name)
        ax.set_xticks(np.arange(len(groups)) + 0.4 - width / 2, groups)
        ax.set(ylabel="AUROC", ylim=(0.3, 1.0), title=title)
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
