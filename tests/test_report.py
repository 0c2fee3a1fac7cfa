"""`online-trav report`: a tiny report end to end (two presets, tiny model, one epoch per
cell), resumed after one cell is removed: only that cell is made again, and a cell from
before the position-free AUROC is scored again."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from typer.testing import CliRunner

from online_trav.cli import app

sys.path.insert(0, str(Path(__file__).parent))
from test_online import TINY  # noqa: E402

SETS = [*TINY, "train.epochs=1", "train.batch_size=2", "train.threads=1"]
ROWS = "supervised,realnvp,autoencoder,no_occlusion,realnvp_flow"
ALSO = "synthetic:snowy@1?seed=2"  # stands in for a real source with ground truth
ARGS = ["synthetic:unpaved,snowy@14", "--rows", ROWS, "--also", ALSO,
        "--eval-frames", "4", "--eval-stride", "2", *[a for s in SETS for a in ("--set", s)]]


def _report(out: Path) -> dict:
    result = CliRunner().invoke(app, ["report", *ARGS, "--out", str(out)])
    assert result.exit_code == 0, result.output
    return json.loads((out / "report.json").read_text()), result.output


def test_tiny_report_end_to_end_and_resumed_after_removing_a_cell(tmp_path):
    out = tmp_path / "report"
    report, output = _report(out)
    rows = {"ours", "supervised", "realnvp", "autoencoder", "no_occlusion", "realnvp_flow"}
    assert set(report["rows"]) == rows
    for row in report["rows"].values():
        assert set(row["conditions"]) == {"all", "unpaved", "snowy"}
        assert 0 <= row["conditions"]["all"]["auroc"] <= 1
        assert 0 <= row["conditions"]["snowy"]["within_row_auroc"] <= 1
    assert set(report["row_prior"]) == {"all", "unpaved", "snowy"}
    assert {m["within_row_auroc"] for m in report["row_prior"].values()} == {0.5}
    _assert_position_free(report)
    assert report["rows"]["supervised"]["train"]["supervised"]
    assert report["rows"]["realnvp_flow"]["train"]["labels"].endswith("labels/base")
    assert report["rows"]["no_occlusion"]["train"]["labels"].endswith("labels/no_occlusion")
    text = (out / "report.md").read_text()
    methods = text.split("## Methods")[1].split("## Ablations")[0]
    # header, rule, ours, supervised, Real-NVP, autoencoder, the row and 2-D position
    # priors, the label-position priors of labels/base and of its gt (the supervised row's)
    table = [line for line in methods.splitlines() if line.startswith("|")]
    assert len(table) == 10 and "all within-row | all position-free" in table[0]
    assert "unpaved AUROC / within-row / position-free / MaxF / AP" in table[0]
    assert len({line.count("|") for line in table}) == 1  # every line has every column
    assert table[7].startswith("| 2-D position prior (reference) |")
    assert table[8].startswith("| Label-position prior of labels/base (reference) |")
    assert table[9].startswith("| Label-position prior of labels/base gt (reference) |")
    assert "| variant | AUROC | within-row | position-free | MaxF | AP | paper AUROC |" in text
    ablations = text.split("## Ablations")[1].split("## Real data")[0]
    real = text.split("## Real data")[1]
    assert "| Row prior | 2-D position prior | Label-position prior of labels/base |" in real
    also = report["other_data"][ALSO]
    # one real frame: no location has pixels of two frames, so no position-free pair
    assert also["position_prior"]["position_free_auroc"] is None
    assert also["ours"]["position_free_auroc"] is None
    assert set(also) == {"ours", "supervised", "realnvp", "autoencoder", "row_prior",
                         "position_prior", "label_position_prior.base",
                         "label_position_prior.base.gt"}
    assert "| Label-position prior of labels/no_occlusion (reference) |" in ablations
    assert "| Row prior (reference) |" in ablations and "gt (reference)" not in ablations
    assert "| Real-NVP instead of FastFlow |" in text and "0.950" in text  # the paper's too
    assert sorted(p.name for p in out.glob("grid_*.png")) == ["grid_snowy.png", "grid_unpaved.png"]

    models = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("models/*/checkpoint.pt")}
    (out / "cells" / "supervised.json").unlink()
    for path in (out / "models" / "supervised").iterdir():
        path.unlink()
    # a cell cached before the within-row AUROC was measured: "–" in its place
    old = json.loads((out / "cells" / "realnvp.json").read_text())
    for level in (old, *old["conditions"].values()):
        del level["within_row_auroc"], level["reference"]["within_row_auroc"]
    (out / "cells" / "realnvp.json").write_text(json.dumps(old))
    # a cell cached before the position-free AUROC: scored again, not shown with a gap
    old = json.loads((out / "cells" / "autoencoder.json").read_text())
    for level in (old, *old["conditions"].values()):
        del level["position_free_auroc"], level["position_prior"], level["label_position_prior"]
    (out / "cells" / "autoencoder.json").write_text(json.dumps(old))
    # and a folder made before the figure's setting takes the one given now
    plan = json.loads((out / "plan.json").read_text())
    del plan["evaluation.location_bins"]
    (out / "plan.json").write_text(json.dumps(plan))
    again, output = _report(out)
    assert "computed 3 cells: models/supervised, cells/supervised, cells/autoencoder" in output
    assert json.loads((out / "plan.json").read_text())["evaluation.location_bins"] == 64
    assert again["rows"]["autoencoder"]["conditions"]["all"]["position_free_auroc"] is not None
    _assert_position_free(again)
    assert again["rows"]["realnvp"]["conditions"]["all"]["within_row_auroc"] is None
    line = next(x for x in output.splitlines() if x.startswith("| Real-NVP on a contrastive"))
    assert line.split(" | ")[1].split(" / ")[1] == "–"
    for name, mtime in models.items():
        if name != "supervised":  # cached cells are not trained again
            assert (out / "models" / name / "checkpoint.pt").stat().st_mtime_ns == mtime
    assert again["rows"]["ours"] == report["rows"]["ours"]

    # cells are cached by row name: other settings are refused, not mixed into the table
    result = CliRunner().invoke(
        app, ["report", *ARGS, "--set", "model.feature_dim=4", "--out", str(out)]
    )
    assert result.exit_code != 0
    assert "model.feature_dim: 8 there, 4 now" in str(result.exception) + result.output

    # a folder made before a setting existed holds what older code did: model.readout centre
    plan = json.loads((out / "plan.json").read_text())
    del plan["model.readout"]
    (out / "plan.json").write_text(json.dumps(plan))
    result = CliRunner().invoke(app, ["report", *ARGS, "--out", str(out)])
    assert result.exit_code != 0
    assert "model.readout: 'centre' there, 'positives' now" in str(result.exception) + result.output
    result = CliRunner().invoke(
        app, ["report", *ARGS, "--set", "model.readout=centre", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output


def _assert_position_free(report: dict) -> None:
    """Every row has its position-free AUROC (None in a condition of two frames where no
    pixel location holds both classes); each prior scores 0.5 there."""
    for row in report["rows"].values():
        assert 0 <= row["conditions"]["all"]["position_free_auroc"] <= 1
        figures = [m["position_free_auroc"] for m in row["conditions"].values()]
        assert all(f is None or 0 <= f <= 1 for f in figures)
    refs = report["references"]
    assert list(refs) == [
        "row_prior", "position_prior", "label_position_prior.base",
        "label_position_prior.base.gt", "label_position_prior.no_occlusion",
    ]
    assert refs["label_position_prior.base.gt"]["rows"] == ["supervised"]
    assert refs["label_position_prior.no_occlusion"]["rows"] == ["no_occlusion"]
    for ref in refs.values():  # None where no location of a condition holds both classes
        assert ref["conditions"]["all"]["position_free_auroc"] == 0.5
        assert {m["position_free_auroc"] for m in ref["conditions"].values()} <= {0.5, None}
        assert set(ref["conditions"]) == {"all", "unpaved", "snowy"}
    assert refs["position_prior"]["conditions"]["all"]["within_row_auroc"] > 0.5
