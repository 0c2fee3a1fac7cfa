"""`online-trav report`: a tiny report end to end (two presets, tiny model, one epoch per
cell), resumed after one cell is removed: only that cell is made again."""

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
ARGS = ["synthetic:unpaved,snowy@14", "--rows", ROWS,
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
    assert report["rows"]["supervised"]["train"]["supervised"]
    assert report["rows"]["realnvp_flow"]["train"]["labels"].endswith("labels/base")
    assert report["rows"]["no_occlusion"]["train"]["labels"].endswith("labels/no_occlusion")
    text = (out / "report.md").read_text()
    methods = text.split("## Methods")[1].split("## Ablations")[0]
    # header, rule, ours, supervised, Real-NVP, autoencoder and the row prior
    table = [line for line in methods.splitlines() if line.startswith("|")]
    assert len(table) == 7 and "all within-row" in table[0]
    assert len({line.count("|") for line in table}) == 1  # every line has every column
    assert "| variant | AUROC | within-row | MaxF | AP | paper AUROC |" in text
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
    again, output = _report(out)
    assert "computed 2 cells: models/supervised, cells/supervised" in output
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
