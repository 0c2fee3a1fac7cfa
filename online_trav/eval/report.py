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

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from online_trav.config import Config
from online_trav.eval.evaluate import evaluate_models
from online_trav.files import read_json, write_json
from online_trav.labeling.run import label_source
from online_trav.labelset import LabelSet
from online_trav.learning.checkpoint import ADDED_SETTINGS, load_model
from online_trav.learning.offline import CHECKPOINT_NAME, train_offline
from online_trav.sources import open_source

SUMMARY_NAME = "train_summary.json"
PLAN_NAME = "plan.json"
SPEED_ONLY = ("train.threads", "train.workers")
"""Settings that change how fast a cell is made, not what it holds: free to differ."""
MAIN_KEYS = ("auroc", "within_row_auroc", "maxf", "ap", "pre", "rec", "fpr", "fnr")
SHORT_KEYS = ("auroc", "within_row_auroc", "maxf", "ap")
PAPER_KEYS = ("auroc", "maxf", "ap")
"""The figures the paper publishes (it has no within-row AUROC)."""
HEADERS = {
    "auroc": "AUROC", "within_row_auroc": "within-row", "maxf": "MaxF", "ap": "AP",
    "pre": "PRE", "rec": "REC", "fpr": "FPR", "fnr": "FNR",
}
ALL = "all"


@dataclass(frozen=True)
class Row:
    """One row of a table: what its labels and its model change against ``ours``."""

    name: str
    title: str
    table: str  # "main" or "ablation"
    labeling: tuple[str, ...] = ()
    model: tuple[str, ...] = ()
    supervised: bool = False
    paper: dict[str, float] | None = None  # published figures on the paper's own data
    labels: str | None = None  # the label variant's folder, where rows share their labeling

    @property
    def label_variant(self) -> str:
        return self.labels or (self.name if self.labeling else "base")


STRIPS = ("labeling.segments.enabled=false",)  # the paper's labels: wheel strips alone
ROWS = (
    Row("ours", "Ours", "main", paper={"auroc": 0.974, "maxf": 0.908, "ap": 0.914}),
    # the method exactly as published: its wheel strips, its objective, its readout C_p
    Row("paper", "The paper's method as published (strips, its objective, readout C_p)", "main",
        labeling=STRIPS, model=("model.readout=centre", "model.row_rank_weight=0"),
        paper={"auroc": 0.974, "maxf": 0.908, "ap": 0.914}, labels="strips"),
    # its p is trained by cross-entropy to be the score; a bank of gt cells would be another
    # method
    Row("supervised", "Supervised upper bound (gt masks)", "main",
        model=("model.readout=centre",), supervised=True),
    Row("realnvp", "Real-NVP on a contrastive encoder, no labels (after Wellhausen et al.)",
        "main", model=("model.method=realnvp",),
        paper={"auroc": 0.654, "maxf": 0.533, "ap": 0.448}),
    Row("autoencoder", "Autoencoder (after Schmid et al.)", "main",
        model=("model.method=autoencoder",), paper={"auroc": 0.726, "maxf": 0.585, "ap": 0.534}),
    Row("no_occlusion", "without occlusion filtering", "ablation",
        labeling=("labeling.occlusion.enabled=false",), paper={"auroc": 0.927}),
    Row("no_denoise", "without denoising", "ablation",
        labeling=("labeling.denoise.enabled=false",), paper={"auroc": 0.886}),
    Row("horizon30", "horizon 30", "ablation", labeling=("labeling.horizon=30",),
        paper={"auroc": 0.950}),
    Row("horizon50", "horizon 50", "ablation", labeling=("labeling.horizon=50",),
        paper={"auroc": 0.963}),
    Row("realnvp_flow", "Real-NVP instead of FastFlow", "ablation", model=("model.flow=realnvp",),
        paper={"auroc": 0.950}),
    Row("mlp_flow", "MLP instead of flow", "ablation", model=("model.flow=mlp",),
        paper={"auroc": 0.595}),
    Row("no_unlabeled", "without unlabeled pixels", "ablation",
        model=("model.unlabeled_loss=false",), paper={"auroc": 0.502}),
    Row("no_contrastive", "without contrastive loss", "ablation",
        model=("model.view_loss=none",), paper={"auroc": 0.927}),
    Row("reconstruction", "reconstruction loss instead", "ablation",
        model=("model.view_loss=reconstruction",), paper={"auroc": 0.935}),
    Row("no_terrain", "without the within-row ranking and grown labels", "ablation",
        labeling=STRIPS, model=("model.row_rank_weight=0",), labels="strips"),
)
BY_NAME = {r.name: r for r in ROWS}


@dataclass
class ReportPlan:
    spec: str
    out: Path
    config: Config
    """The base configuration; ``train.max_minutes`` is the per-cell training budget."""
    configure: Callable[[tuple[str, ...]], Config]
    """The base configuration with more ``dotted.key=value`` overrides."""
    rows: tuple[Row, ...] = ROWS
    eval_frames: int = 101
    eval_stride: int = 2
    eval_seed: int = 1
    also: tuple[str, ...] = ()
    """Further sources with ground truth (real data) every main-table row is scored on."""


def eval_spec(presets: list[str], frames: int, seed: int) -> str:
    """The spec's presets on another seed of the world: held-out frames of each."""
    return f"synthetic:{','.join(presets)}@{frames}?seed={seed}"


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


def _flat(tree: dict, prefix: str = "") -> dict:
    flat = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            flat.update(_flat(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def check_plan(plan: ReportPlan) -> None:
    """The folder's cells were made with this spec and these settings (or it is new):
    cached cells are keyed by row name alone, so a changed default, budget or model
    setting would otherwise be mixed silently into one table."""
    settings = _flat(plan.config.model_dump(mode="json"))
    wanted = {
        "spec": plan.spec, "eval_frames": plan.eval_frames, "eval_stride": plan.eval_stride,
        "eval_seed": plan.eval_seed,
        **{k: v for k, v in settings.items() if k not in SPEED_ONLY},
    }
    path = plan.out / PLAN_NAME
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json(path, wanted, indent=1)
        return
    # a setting added after the folder was made held the value older code had
    added = {f"{section}.{key}": value for (section, key), value in ADDED_SETTINGS.items()}
    held = {**added, **read_json(path)}
    differ = [
        (k, held.get(k), wanted.get(k))
        for k in sorted(held | wanted)
        if held.get(k) != wanted.get(k)
    ]
    if differ:
        shown = "; ".join(f"{k}: {a!r} there, {b!r} now" for k, a, b in differ[:4])
        raise ValueError(
            f"report folder {plan.out} holds cells made with other settings ({shown}); give"
            " the same ones (--config, --set, --minutes) or another --out"
        )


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


def _fmt(value: float | None) -> str:
    return "–" if value is None else f"{value:.3f}"


def markdown(report: dict) -> str:
    """The two tables in the paper's layout, the paper's figures beside ours."""
    rows = report["rows"]
    conditions = report["conditions"]
    budget = report["budget_minutes"]
    short = " / ".join(HEADERS[k] for k in SHORT_KEYS)
    lines = [
        "# The paper's tables on the synthetic world",
        "",
        f"Trained on `{report['spec']}` (one model per row, every condition's labels), "
        f"evaluated on `{report['eval']['source']}` stride {report['eval']['stride']}. "
        f"Training budget per cell: {budget if budget is not None else 'none'} min "
        f"(at most {report['max_epochs']} epochs).",
        "",
        "## Methods",
        "",
        "| method | " + " | ".join(f"{c} {short}" for c in conditions)
        + " | " + " | ".join(f"all {HEADERS[k]}" if k in SHORT_KEYS else HEADERS[k]
                             for k in MAIN_KEYS)
        + f" | paper {' / '.join(HEADERS[k] for k in PAPER_KEYS)} |",
        "|---|" + "---|" * (len(conditions) + len(MAIN_KEYS) + 1),
    ]

    def main_line(title: str, by: dict, paper: dict | None) -> str:
        per = [" / ".join(_fmt(by[c][k]) for k in SHORT_KEYS) for c in conditions]
        overall = [_fmt(by[ALL][k]) for k in MAIN_KEYS]
        published = " / ".join(_fmt((paper or {}).get(k)) for k in PAPER_KEYS) if paper else "–"
        return f"| {title} | " + " | ".join(per + overall) + f" | {published} |"

    for row in rows.values():
        if row["table"] == "main":
            lines.append(main_line(row["title"], row["conditions"], row["paper"]))
    lines.append(main_line("Row prior (reference)", report["row_prior"], None))
    lines += [
        "",
        "## Ablations (all conditions)",
        "",
        "| variant | " + " | ".join(HEADERS[k] for k in SHORT_KEYS) + " | paper AUROC |",
        "|---|" + "---|" * (len(SHORT_KEYS) + 1),
    ]
    for row in rows.values():
        if row["table"] == "ablation" or row["title"] == "Ours":
            by = row["conditions"][ALL]
            paper = (row["paper"] or {}).get("auroc")
            lines.append(f"| {row['title']} | " + " | ".join(_fmt(by[k]) for k in SHORT_KEYS)
                         + f" | {_fmt(paper)} |")
    if report["other_data"]:
        lines += [
            "",
            "## Real data (models trained on the synthetic world)",
            "",
            "| source | " + " | ".join(rows[n]["title"] if n in rows else "Row prior"
                                        for n in next(iter(report["other_data"].values())))
            + " |",
            "|---|" + "---|" * len(next(iter(report["other_data"].values()))),
        ]
        for spec, by in report["other_data"].items():
            lines.append(f"| `{spec}` | " + " | ".join(
                " / ".join(_fmt(m[k]) for k in SHORT_KEYS) for m in by.values()) + " |")
        lines.append("")
        lines.append(f"Each cell: {short}. The paper on RELLIS-3D (trained there), AUROC / "
                     "MaxF / AP: "
                     "Ours 0.904 / 0.862 / 0.916, Real-NVP 0.563 / 0.700 / 0.571, "
                     "AE 0.735 / 0.744 / 0.708.")
    return "\n".join(lines) + "\n"


def _color(score: np.ndarray) -> np.ndarray:
    """A score map in [0, 1] as an RGB image (turbo colour map)."""
    gray = np.clip(score * 255, 0, 255).astype(np.uint8)
    return cv2.applyColorMap(gray, cv2.COLORMAP_TURBO)[..., ::-1]


def _mask_image(mask: np.ndarray) -> np.ndarray:
    """1 white, 0 black, 255 (ignore) grey."""
    out = np.where(mask == 1, 255, 0).astype(np.uint8)
    out[mask == 255] = 128
    return np.repeat(out[..., None], 3, axis=2)


def _titled(tile: np.ndarray, title: str) -> np.ndarray:
    """The tile with its title written in its top-left corner."""
    tile = np.ascontiguousarray(tile)
    scale = max(tile.shape[0] / 400, 0.3)
    for color, width in (((0, 0, 0), 3), ((255, 255, 255), 1)):
        cv2.putText(tile, title, (4, int(16 * scale) + 4), cv2.FONT_HERSHEY_SIMPLEX, scale,
                    color, width, cv2.LINE_AA)
    return tile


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
        tiles = [_titled(frame.image, f"{condition} frame {frame.index}"),
                 _titled(_mask_image(labels.label(i)), "PU label")]
        if frame.gt_mask is not None:
            tiles.append(_titled(_mask_image(frame.gt_mask), "ground truth"))
        tiles += [_titled(_color(m.score(frame.image)[0].numpy()), title)
                  for title, m in models.items()]
        path = plan.out / f"grid_{condition}.png"
        cv2.imwrite(str(path), np.concatenate(tiles, axis=0)[..., ::-1])
        written.append(str(path))
    return written


def select_rows(names: str | None) -> tuple[Row, ...]:
    """Rows by comma-separated name (None: all); ``ours`` always comes first."""
    if names is None:
        return ROWS
    wanted = [n.strip() for n in names.split(",") if n.strip()]
    unknown = [n for n in wanted if n not in BY_NAME]
    if unknown:
        raise ValueError(f"--rows: unknown {', '.join(unknown)}; known: {', '.join(BY_NAME)}")
    return tuple(r for r in ROWS if r.name in {"ours", *wanted})
