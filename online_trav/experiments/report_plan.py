"""What a report is made of: the rows of the paper's two tables, what each changes against
``ours``, and the plan that says where the cells go and with which settings."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlencode

from online_trav.config import Config
from online_trav.files import read_json, write_json
from online_trav.learning.checkpoint import ADDED_SETTINGS

PLAN_NAME = "plan.json"
SPEED_ONLY = ("train.threads", "train.workers")
"""Settings that change how fast a cell is made, not what it holds: free to differ."""
FIGURE_SETTINGS = (
    "evaluation.location_bins", "evaluation.hazard_min_pixels", "evaluation.hazard_window",
)
"""Settings of figures added after a folder's cells were made: such a folder takes the
value given now, since the cells that lack the figure are scored again with it (the
position-free AUROC), or were scored on frames without hazards, where the hazard figure's
settings change nothing."""
SHORT_KEYS = ("auroc", "within_row_auroc", "position_free_auroc", "maxf", "ap")
MAIN_KEYS = (*SHORT_KEYS, "pre", "rec", "fpr", "fnr")
HAZARD_KEYS = {"auroc": "hazard AUROC", "missed_share": "missed"}
"""The figures of a scorer's ``hazards`` the tables add where the frames carried hazards."""
PAPER_KEYS = ("auroc", "maxf", "ap")
"""The figures the paper publishes (it has no within-row or position-free AUROC)."""
HEADERS = {
    "auroc": "AUROC", "within_row_auroc": "within-row", "position_free_auroc": "position-free",
    "maxf": "MaxF", "ap": "AP", "pre": "PRE", "rec": "REC", "fpr": "FPR", "fnr": "FNR",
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


def eval_spec(presets: list[str], frames: int, seed: int, hazards: str | None = None) -> str:
    """The spec's presets on another seed of the world: held-out frames of each, with the
    spec's hazards where it asks for them (``?hazards=1``)."""
    query = urlencode({"seed": seed, **({} if hazards is None else {"hazards": hazards})})
    return f"synthetic:{','.join(presets)}@{frames}?{query}"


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
    saved = read_json(path)
    adopted = {k: wanted[k] for k in FIGURE_SETTINGS if k not in saved and k in wanted}
    held = {**added, **adopted, **saved}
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
    if adopted:  # from now on the folder's cells are made with it
        write_json(path, {**saved, **adopted}, indent=1)


def select_rows(names: str | None) -> tuple[Row, ...]:
    """Rows by comma-separated name (None: all); ``ours`` always comes first."""
    if names is None:
        return ROWS
    wanted = [n.strip() for n in names.split(",") if n.strip()]
    unknown = [n for n in wanted if n not in BY_NAME]
    if unknown:
        raise ValueError(f"--rows: unknown {', '.join(unknown)}; known: {', '.join(BY_NAME)}")
    return tuple(r for r in ROWS if r.name in {"ours", *wanted})
