"""One ownership rule for every command that writes a folder (issue 35, faults 1 to 3 and
5): every writing command against every kind of existing folder, refusing or owning it,
and a refused folder left exactly as it was; a folder's kind read from its names; the lock
held while a command writes and gone after it."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from online_trav.cli import app
from online_trav.ownership import (
    COMPARISON,
    EVALUATION,
    LABEL_SET,
    LIVE_RUN,
    REPORT,
    TRAINING_RUN,
    survey,
)
from online_trav.runlock import LOCK_NAME

sys.path.insert(0, str(Path(__file__).parent))
from test_online import SOURCE, TINY  # noqa: E402
from toy_world import toy_labelset  # noqa: E402

runner = CliRunner()
SETS = [a for s in TINY for a in ("--set", s)]
CAMERA = ["--set", "sources.rosbag.K=[[50,0,16],[0,50,12],[0,0,1]]"]


# --- the folders: one of each kind, made once and copied into each test ----------------


@pytest.fixture(scope="module")
def made(tmp_path_factory, tiny_run) -> dict[str, Path]:
    """A folder of each kind (and the inputs the commands read: a label set, a run)."""
    root = tmp_path_factory.mktemp("kinds")
    folders = {"empty": root / "empty", "user": root / "user"}
    folders["empty"].mkdir()
    folders["user"].mkdir()
    (folders["user"] / "notes.txt").write_text("my own notes\n")
    folders["label set"] = toy_labelset(root / "labels", count=4, seed=0)
    folders["stream run"] = tiny_run
    trained = runner.invoke(app, _train(folders["label set"], root / "trained"))
    assert trained.exit_code == 0, trained.output
    folders["training run"] = root / "trained"
    folders["report"] = _fake(root / "report", {"plan.json": "{}", "report.md": "# report\n"})
    (folders["report"] / "cells").mkdir()
    folders["evaluation"] = _fake(root / "evaluation", {"summary.json": '{"auroc": 0.5}\n'})
    folders["comparison"] = _fake(
        root / "comparison", {"summary.json": "{}\n", "compare.png": "not a png"}
    )
    return folders


def _fake(folder: Path, files: dict[str, str]) -> Path:
    folder.mkdir()
    for name, text in files.items():
        (folder / name).write_text(text)
    return folder


def _train(labels: Path, out: Path, *extra: str) -> list[str]:
    return ["train", "--labels", str(labels), "--out", str(out), *SETS,
            "--set", "train.epochs=1", *extra]


def _snapshot(folder: Path) -> dict[str, str]:
    """Every path under ``folder`` with a hash of its bytes (folders: '/')."""
    return {
        str(p.relative_to(folder)): "/" if p.is_dir() else hashlib.sha1(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
    }


# --- the commands: how each is called on a folder, and which kinds it owns -------------


def _arguments(command: str, folder: Path, made: dict[str, Path]) -> list[str]:
    run, labels = made["stream run"], made["label set"]
    checkpoint = str(run / "online_checkpoint.pt")
    stream = ["stream", SOURCE, "--lockstep", "1", *SETS]
    ros2 = ["ros2", "--image", "/camera/image", "--points", "/lidar/points", *SETS, *CAMERA]
    return {
        "stream": [*stream, "--stop", "4", "--out", str(folder)],
        "stream --resume": [*stream, "--stop", "8", "--resume", str(folder)],
        "ros2": [*ros2, "--out", str(folder)],
        "ros2 --resume": [*ros2, "--resume", str(folder)],
        "label": ["label", SOURCE, "--stop", "4", "--out", str(folder), *SETS],
        "label --overwrite": ["label", SOURCE, "--stop", "4", "--out", str(folder), *SETS,
                              "--overwrite"],
        "train": _train(labels, folder),
        "train --resume": _train(labels, folder, "--resume", "--set", "train.epochs=2"),
        "eval": ["eval", SOURCE, "--stop", "2", "--model", checkpoint, "--out", str(folder),
                 *SETS],
        "compare": ["compare", SOURCE, "--online", str(run), "--no-score", "--out",
                    str(folder), *SETS],
        "report": ["report", "synthetic:unpaved@3", "--out", str(folder), *SETS],
    }[command]


OWNS = {  # command: (the kind it makes, the existing folders it takes)
    "stream": (LIVE_RUN, {"empty"}),
    "stream --resume": (LIVE_RUN, {"empty", "stream run"}),
    "ros2": (LIVE_RUN, {"empty"}),
    "ros2 --resume": (LIVE_RUN, {"empty", "stream run"}),
    "label": (LABEL_SET, {"empty"}),
    "label --overwrite": (LABEL_SET, {"empty", "label set"}),
    "train": (TRAINING_RUN, {"empty"}),
    "train --resume": (TRAINING_RUN, {"training run"}),
    "eval": (EVALUATION, {"empty", "evaluation"}),
    "compare": (COMPARISON, {"empty", "comparison"}),
    "report": (REPORT, {"empty", "report"}),
}
KINDS = ("empty", "label set", "stream run", "report", "user", "training run", "evaluation",
         "comparison")


@pytest.fixture()
def stubbed(monkeypatch):
    """The two commands whose own work is long or waits for data: a report that writes
    its table at once, a ROS 2 node that stops before its first message."""
    from online_trav.experiments import report

    def quick_report(plan) -> dict:
        (plan.out / "plan.json").write_text("{}")
        (plan.out / "report.md").write_text("# report\n")
        return {"computed": [], "grids": []}

    monkeypatch.setattr(report, "run_report", quick_report)
    if _has_zenoh():
        from online_trav.ros2.node import TraversabilityNode

        monkeypatch.setattr(TraversabilityNode, "run", lambda self, session: None)


def _has_zenoh() -> bool:
    try:
        import zenoh  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("command", list(OWNS))
def test_every_writing_command_refuses_or_owns_every_kind_of_folder(
    command, kind, made, tmp_path, stubbed
):
    if command.startswith("ros2") and not _has_zenoh():
        pytest.skip("the ROS 2 node needs eclipse-zenoh (pip install -e '.[ros2]')")
    folder = tmp_path / "folder"
    shutil.copytree(made[kind], folder)
    before = _snapshot(folder)
    result = runner.invoke(app, _arguments(command, folder, made))
    makes, takes = OWNS[command]
    assert "Traceback" not in result.output
    if kind in takes:
        assert result.exit_code == 0, result.output
        assert survey(folder).kind is makes, sorted(survey(folder).names)
        assert not (folder / LOCK_NAME).exists()  # released
        return
    assert result.exit_code == 2, result.output
    errors = [line for line in result.output.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and str(folder) in errors[0], result.output
    assert _snapshot(folder) == before  # nothing written, nothing removed, no lock file


# --- a folder's kind from its names -----------------------------------------------------


@pytest.mark.parametrize(
    "names, kind",
    [
        ([], None),
        ([LOCK_NAME, "live.rrd"], None),
        (["summary.json"], EVALUATION),
        (["summary.json", "compare.png"], COMPARISON),
        (["replay.db", "replay.db-wal", "summary.json", "stream.rrd"], LIVE_RUN),
        (["model.json"], LIVE_RUN),  # a run killed before its first checkpoint
        (["images", "labels", "summary.json"], LABEL_SET),
        (["checkpoint.pt", "summary.json"], TRAINING_RUN),
        (["plan.json", "labels", "models", "cells"], REPORT),  # its labels/ is no label set
    ],
)
def test_a_folder_kind_is_read_from_its_names(tmp_path, names, kind):
    for name in names:
        if "." in name:
            (tmp_path / name).write_text("x")
        else:
            (tmp_path / name).mkdir()
    found = survey(tmp_path)
    assert found.kind is kind and not found.extra


def test_a_mixed_folder_and_a_user_folder_say_what_they_hold(tmp_path):
    for name in ("images", "labels", "replay.db", "summary.json"):
        (tmp_path / name).write_text("x")
    assert survey(tmp_path).what().startswith("a stream run and a label set mixed")
    user = tmp_path / "user"
    user.mkdir()
    (user / "notes.txt").write_text("x")
    assert survey(user).what() == "files that online-trav did not write (notes.txt)"
    (tmp_path / "notes.txt").write_text("x")
    run = tmp_path / "run"
    run.mkdir()
    for name in ("replay.db", "notes.txt"):
        (run / name).write_text("x")
    assert survey(run).kind is LIVE_RUN and survey(run).extra == ["notes.txt"]


def test_the_kinds_know_the_names_their_commands_write():
    """ownership.py spells the names without importing their writers: kept equal here."""
    from online_trav.eval.prequential_state import STATE_NAME
    from online_trav.experiments.report import SUMMARY_NAME as TRAIN_SUMMARY
    from online_trav.experiments.report_plan import PLAN_NAME
    from online_trav.labelset import ENTRIES
    from online_trav.learning.offline import CHECKPOINT_NAME as OFFLINE_CHECKPOINT
    from online_trav.online import run_folder

    for name in (run_folder.REPLAY_NAME, run_folder.CHECKPOINT_NAME, run_folder.MODEL_NAME,
                 run_folder.PLOT_NAME, STATE_NAME):
        assert LIVE_RUN.marked_by(name), name
    assert all(LABEL_SET.writes(n) for n in ENTRIES)
    assert TRAINING_RUN.marked_by(OFFLINE_CHECKPOINT) and TRAINING_RUN.marked_by(TRAIN_SUMMARY)
    assert REPORT.marked_by(PLAN_NAME)


# --- fault 1: a stream into a label set; fault 2: eval and compare onto a run ----------


def test_a_stream_into_a_label_set_is_refused_and_the_set_kept(made, tmp_path):
    labels = tmp_path / "L"
    result = runner.invoke(app, ["label", SOURCE, "--stop", "6", "--out", str(labels), *SETS])
    assert result.exit_code == 0, result.output
    summary = (labels / "summary.json").read_text()
    result = runner.invoke(app, ["stream", SOURCE, "--stop", "4", "--out", str(labels), *SETS])
    assert result.exit_code == 2
    assert f"error: --out {labels} holds a label set" in result.output
    assert "give stream a new or empty folder" in result.output
    assert (labels / "summary.json").read_text() == summary
    assert not (labels / "replay.db").exists() and not (labels / "online_checkpoint.pt").exists()


def test_eval_and_compare_onto_a_run_keep_its_summary(made, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(made["stream run"], run)
    summary = json.loads((run / "summary.json").read_text())
    for command in ("eval", "compare"):
        result = runner.invoke(app, _arguments(command, run, made))
        assert result.exit_code == 2 and f"--out {run} holds a stream run" in result.output
    assert json.loads((run / "summary.json").read_text()) == summary


# --- fault 3: ros2 --resume holds the run folder ----------------------------------------

HOLD = "import sys, time; from online_trav.runlock import run_lock\n" \
    "with run_lock(sys.argv[1]):\n    print('held', flush=True); time.sleep(60)"


def test_ros2_resume_takes_the_run_lock(made, tmp_path, stubbed):
    if not _has_zenoh():
        pytest.skip("the ROS 2 node needs eclipse-zenoh")
    run = tmp_path / "run"
    shutil.copytree(made["stream run"], run)
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(run)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        result = runner.invoke(app, _arguments("ros2 --resume", run, made))
        assert result.exit_code == 2
        assert f"error: {run} is in use by process {holder.pid}" in result.output
    finally:
        holder.kill()
        holder.wait()
    result = runner.invoke(app, _arguments("ros2 --resume", run, made))  # the lock was stale
    assert result.exit_code == 0, result.output
    assert not (run / LOCK_NAME).exists()


# --- fault 5: nothing left in a refused folder ------------------------------------------


def test_a_report_refused_for_its_plan_leaves_no_lock(tmp_path):
    (tmp_path / "plan.json").write_text('{"spec": "synth')
    result = runner.invoke(app, ["report", "synthetic:unpaved", "--out", str(tmp_path)])
    assert result.exit_code == 2 and "not valid JSON" in result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.json"]


def test_a_refused_new_folder_is_not_made(tmp_path):
    out = tmp_path / "a" / "new"
    result = runner.invoke(app, ["stream", SOURCE, "--stop", "4", "--init",
                                 str(tmp_path / "none.pt"), "--out", str(out), *SETS])
    assert result.exit_code == 2 and "none.pt does not exist" in result.output
    assert not out.exists()
