"""The faults of issue 26 that end in one ``error:`` line (exit 2, no traceback, nothing
half written), and a trainer that cannot publish garbage."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from online_trav.cli import app
from online_trav.files import write_json
from online_trav.online.run_folder import CHECKPOINT_NAME
from online_trav.online.step_guard import FiniteSteps

sys.path.insert(0, str(Path(__file__).parent))
from test_online import SOURCE, TINY, tiny  # noqa: E402

runner = CliRunner()


def _sets(*extra: str) -> list[str]:
    return [a for s in [*TINY, *extra] for a in ("--set", s)]


def _fails_cleanly(result, *expected: str) -> None:
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    line = next(x for x in result.output.splitlines() if x.startswith("error: "))
    for part in expected:
        assert part in line, line


# --- row 8: learning rates that train to NaN --------------------------------------------


def test_a_non_finite_setting_is_an_error_naming_its_key(tmp_path):
    result = runner.invoke(
        app, ["stream", SOURCE, "--out", str(tmp_path / "run"), *_sets("online.lr=1e999")]
    )
    _fails_cleanly(result, "online.lr")
    assert not (tmp_path / "run").exists()


def test_the_guard_skips_and_restores_a_step_that_is_not_finite():
    layer = torch.nn.Linear(3, 1)
    before = layer.weight.detach().clone()
    guard = FiniteSteps(limit=2, max_ratio=100.0)
    for lr, scale in ((float("inf"), 1.0), (1.0, float("nan"))):  # weights, then loss
        optimizer = torch.optim.SGD(layer.parameters(), lr=lr)
        kept = guard.keep(layer)
        loss = layer(torch.ones(1, 3)).sum() * scale
        loss.backward()
        assert not guard.step(loss, [optimizer], kept)
        assert torch.equal(layer.weight, before)
        optimizer.zero_grad()
    assert guard.exhausted and guard.skipped == 2
    optimizer = torch.optim.SGD(layer.parameters(), lr=0.1)
    kept = guard.keep(layer)
    loss = layer(torch.ones(1, 3)).sum()
    loss.backward()
    assert guard.step(loss, [optimizer], kept) and not guard.exhausted
    assert not torch.equal(layer.weight, before) and guard.skipped == 2


def test_a_diverging_trainer_stops_learning_and_scores_on_with_finite_weights(tmp_path):
    run = tmp_path / "run"
    args = ["stream", SOURCE, "--stop", "20", "--out", str(run), "--lockstep", "1"]
    result = runner.invoke(
        app,
        [
            *args,
            "--encoder-steps",
            "0.3",
            # head steps of the cell heads, which diverge too: the tiny frames' views seldom
            # hold a labeled pixel, so the local branch's head steps would stay finite
            *_sets("online.lr=1e30", "online.head_lr=1e30", "model.local_weight=0"),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "error: online learning stopped: 5 steps in a row" in result.output
    assert "online.lr" in result.output and "online.head_lr" in result.output
    summary = json.loads((run / "summary.json").read_text())
    assert summary["nonfinite_steps"] == 5 and "stopped" in summary["learning_stopped"]
    assert summary["frames"] == 20 and summary["prequential"]["overall"]["auroc"] is not None
    state = torch.load(run / CHECKPOINT_NAME, weights_only=True)
    for weights in (state["model"], state["average"]["model"]):
        assert all(torch.isfinite(v).all() for v in weights.values() if v.is_floating_point())


# --- rows 7, 9, 12: sources and presets that cannot be read -----------------------------


@pytest.mark.parametrize("rate", ["0", "-1", "nan", "fast"])
def test_a_rate_that_is_not_a_positive_number_is_named(drive, tmp_path, rate):
    result = runner.invoke(
        app, ["stream", f"kitti:{drive}?rate={rate}", "--out", str(tmp_path / "run"), *_sets()]
    )
    _fails_cleanly(result, f"?rate={rate}", "positive")
    assert not (tmp_path / "run").exists()  # nothing half written


@pytest.mark.parametrize("kind", ["empty", "random", "text", "folder"])
def test_a_file_that_is_not_a_bag_is_named(tmp_path, kind):
    bag = tmp_path / "drive.bag"
    if kind == "folder":  # a ROS 2 bag folder without its metadata.yaml
        bag.mkdir()
    else:
        bag.write_bytes({"empty": b"", "random": bytes(range(256)) * 4, "text": b"hello"}[kind])
    result = runner.invoke(app, ["info", f"rosbag:{bag}?image=/image"])
    _fails_cleanly(result, f"rosbag:{bag}: not a readable ROS 1 or ROS 2 bag")


def test_binary_calibration_and_preset_files_are_named(drive, tmp_path):
    preset = tmp_path / "preset.yaml"
    preset.write_bytes(bytes(range(128, 256)))
    _fails_cleanly(runner.invoke(app, ["info", "synthetic:unpaved", "--config", str(preset)]),
                   f"config file {preset}")
    calib = drive.parent / "calib_cam_to_cam.txt"
    calib.write_bytes(bytes(range(128, 256)))
    _fails_cleanly(runner.invoke(app, ["info", f"kitti:{drive}"]), f"{calib}: not a text file")


# --- row 10: a run folder that cannot be written ----------------------------------------


def test_an_out_folder_under_a_file_is_named(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    run = tmp_path / "file" / "run"
    result = runner.invoke(app, ["stream", SOURCE, "--stop", "2", "--out", str(run), *_sets()])
    _fails_cleanly(result, str(tmp_path / "file"), "Not a directory")


def test_a_full_disk_at_the_checkpoint_is_one_error_line_and_leaves_no_temporary_file(
    tmp_path, monkeypatch
):
    def full_disk(payload, path) -> None:
        Path(path).write_bytes(b"PK\x03\x04 half a checkpoint")
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 704 vs 598")

    monkeypatch.setattr(torch, "save", full_disk)
    run = tmp_path / "run"
    args = ["stream", SOURCE, "--stop", "10", "--out", str(run), "--lockstep", "1", *_sets()]
    _fails_cleanly(runner.invoke(app, args), f"{run / CHECKPOINT_NAME}: could not write", "full")
    assert not (run / f"{CHECKPOINT_NAME}.tmp").exists() and not (run / CHECKPOINT_NAME).exists()


def test_a_full_disk_on_a_background_thread_is_raised_as_it_is():
    from online_trav.online.worker import OrderedWorker

    def full(path: str) -> None:
        raise OSError(28, "No space left on device", path)

    worker = OrderedWorker("bookkeeping", 2)
    worker.submit(full, "run/replay.db")
    with pytest.raises(OSError, match="No space left") as err:
        worker.close()
    assert err.value.filename == "run/replay.db"


def test_a_replay_memory_that_is_no_database_is_named(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "replay.db").write_bytes(b"not a database" * 100)
    result = runner.invoke(app, ["stream", SOURCE, "--stop", "2", "--resume", str(run), *_sets()])
    _fails_cleanly(result, f"replay memory {run / 'replay.db'}", "not a database")


# --- row 12: run, report and label-set files that cannot be read ------------------------


@pytest.mark.parametrize(
    "text, problem", [('{"spec": "synth', "not valid JSON"), ("[1, 2]", "expected a JSON object")]
)
def test_a_broken_report_plan_is_named(tmp_path, text, problem):
    (tmp_path / "plan.json").write_text(text)
    result = runner.invoke(app, ["report", "synthetic:unpaved", "--out", str(tmp_path)])
    _fails_cleanly(result, f"{tmp_path / 'plan.json'}: {problem}")


def test_truncated_cells_and_summaries_are_named(tmp_path):
    from online_trav.experiments.report import _read

    cell = tmp_path / "cells" / "ours.json"
    cell.parent.mkdir()
    cell.write_text('{"conditions": {"all": {"auroc": 0.8')
    with pytest.raises(ValueError, match=f"{cell}: not valid JSON"):
        _read(cell)
    run = tmp_path / "run"
    run.mkdir()
    (run / "summary.json").write_bytes(b'{"frames": 3, "prequ')
    result = runner.invoke(app, ["compare", SOURCE, "--online", str(run), "--no-score"])
    _fails_cleanly(result, f"{run / 'summary.json'}: not valid JSON")
    # a run killed before its first checkpoint: its model.json says it is a stream run
    write_json(run / "model.json", tiny().model.model_dump(mode="json"))
    resumed = runner.invoke(app, ["stream", SOURCE, "--stop", "2", "--resume", str(run), *_sets()])
    _fails_cleanly(resumed, f"{run / 'summary.json'}: not valid JSON")
