"""Online versus offline: both models scored on the same frames, per condition, beside the
row prior and the online run's own prequential figures (scored before training on them)."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from pathlib import Path

from online_trav.config import Config
from online_trav.eval.evaluate import evaluate_model
from online_trav.frames import Frame
from online_trav.learning.online import CHECKPOINT_NAME

TABLE_KEYS = ("auroc", "maxf", "ap")


def _per_condition(result: dict) -> dict[str, dict]:
    groups = {"all": result}
    groups.update(result.get("conditions", {}))
    return groups


def _prequential(run: Path) -> dict[str, dict]:
    """The run's prequential figures per condition (the last segment of each condition)."""
    summary_path = run / "summary.json"
    if not summary_path.is_file():
        return {}
    pre = json.loads(summary_path.read_text()).get("prequential")
    if not pre:
        return {}
    out = {"all": pre["overall"]}
    for seg in pre["segments"]:
        out[seg["condition"]] = seg
    return out


def compare_runs(
    run: Path, offline_checkpoint: Path, frames: Callable[[str], Iterable[Frame]], config: Config
) -> dict:
    """``frames(name)`` is called once per model ("online", "offline"), so each pass reads
    the source afresh (and may show its own progress bar)."""
    online_ckpt = Path(run) / CHECKPOINT_NAME
    online = evaluate_model(online_ckpt, frames("online"), config)
    offline = evaluate_model(offline_checkpoint, frames("offline"), config)
    prequential = _prequential(Path(run))
    table = {}
    for name, on in _per_condition(online).items():
        off = _per_condition(offline)[name]
        row = {
            "online": {k: on[k] for k in TABLE_KEYS},
            "offline": {k: off[k] for k in TABLE_KEYS},
            "reference": {k: on["reference"][k] for k in TABLE_KEYS},
        }
        if name in prequential:
            row["online_prequential"] = {k: prequential[name].get(k) for k in TABLE_KEYS}
        table[name] = row
    return {
        "online_checkpoint": str(online_ckpt),
        "offline_checkpoint": str(offline_checkpoint),
        "frames": online["frames"],
        "conditions": table,
    }


def format_table(result: dict) -> str:
    columns = ("online", "online_prequential", "offline", "reference")
    lines = [f"{'condition':<12}{'scorer':<20}" + "".join(f"{k:>8}" for k in TABLE_KEYS)]
    for name, row in result["conditions"].items():
        for col in columns:
            if col in row:
                values = "".join(
                    f"{row[col][k]:8.3f}" if row[col][k] is not None else f"{'-':>8}"
                    for k in TABLE_KEYS
                )
                lines.append(f"{name:<12}{col:<20}{values}")
    return "\n".join(lines)


def plot_comparison(result: dict, path: Path) -> None:
    """Grouped AUROC bars per condition for every scorer."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = list(result["conditions"])
    columns = ("online", "online_prequential", "offline", "reference")
    fig, ax = plt.subplots(figsize=(max(6, 2 * len(names)), 4))
    width = 0.8 / len(columns)
    for i, col in enumerate(columns):
        values = [(result["conditions"][n].get(col) or {}).get("auroc") or 0 for n in names]
        ax.bar(np.arange(len(names)) + i * width, values, width, label=col)
    ax.set_xticks(np.arange(len(names)) + 0.4 - width / 2, names)
    ax.set(ylabel="AUROC", ylim=(0.3, 1.0), title="online versus offline")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
