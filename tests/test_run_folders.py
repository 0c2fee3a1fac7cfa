"""Run folders that never lose or mix data (issue 26): one owner at a time, a run killed
before its first checkpoint resumes with its frames, every session's summary is kept,
label sets are never mixed, and a signal ends a stream between two frames."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from online_trav.cli import app
from online_trav.online.run_folder import CHECKPOINT_NAME
from online_trav.online.trainer import OnlineTrainer
from online_trav.runlock import LOCK_NAME, run_lock
from replay import ReplayMemory

sys.path.insert(0, str(Path(__file__).parent))
from test_online import SOURCE, TINY, _stream, tiny  # noqa: E402

runner = CliRunner()
SETS = [a for s in TINY for a in ("--set", s)]


# --- a run folder has one owner (row 5) -------------------------------------------------


HOLD = "import sys, time; from online_trav.runlock import run_lock\n" \
    "with run_lock(sys.argv[1]):\n    print('held', flush=True); time.sleep(60)"


def test_a_second_process_cannot_take_a_held_run_folder(drive, tmp_path):
    run = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(run)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        result = runner.invoke(app, ["stream", f"kitti:{drive}", "--no-learn", "--out", str(run)])
        assert result.exit_code == 2 and "Traceback" not in result.output
        assert f"error: {run} is in use by process {holder.pid}" in result.output
        assert not (run / "summary.json").exists()
    finally:
        holder.kill()
        holder.wait()
    # the kernel dropped the killed holder's lock: its PID in the file is a stale lock
    assert (run / LOCK_NAME).read_text().strip() == str(holder.pid)
    result = runner.invoke(app, ["stream", f"kitti:{drive}", "--no-learn", "--out", str(run)])
    assert result.exit_code == 0, result.output
    assert (run / "summary.json").is_file() and not (run / LOCK_NAME).exists()  # released


def test_a_report_folder_has_one_owner_too(tmp_path):
    """Two reports on one --out would train the same cells and write one table over the
    other: the second is refused before it labels anything."""
    out = tmp_path / "report"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(out)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        result = runner.invoke(app, ["report", "synthetic:unpaved@3", "--out", str(out)])
        assert result.exit_code == 2 and "Traceback" not in result.output
        assert f"error: {out} is in use by process {holder.pid}" in result.output
        assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]
    finally:
        holder.kill()
        holder.wait()


def test_the_lock_names_its_owner_warns_on_a_stale_one_and_leaves_no_empty_folder(
    tmp_path, caplog
):
    run = tmp_path / "run"
    with run_lock(run):
        assert (run / LOCK_NAME).read_text() == f"{os.getpid()}\n"
        with pytest.raises(ValueError, match=f"in use by process {os.getpid()}"), run_lock(run):
            pass
    assert not run.exists()  # made for the lock alone, and nothing else came
    run.mkdir()
    (run / LOCK_NAME).write_text("999999\n")
    with caplog.at_level(logging.WARNING), run_lock(run):
        pass
    assert any("process 999999 ended" in r.message for r in caplog.records)
    assert run.is_dir() and not (run / LOCK_NAME).exists()


# --- a run killed before its first checkpoint resumes with its frames (row 2) -----------


def test_resume_without_a_checkpoint_keeps_the_stored_frames_and_says_so(tmp_path, caplog):
    run = tmp_path / "run"
    _stream(tiny("online.lockstep=1"), run, frames=12)
    # what a SIGKILL inside the first online.checkpoint_every_s leaves: the replay memory
    (run / CHECKPOINT_NAME).unlink()
    (run / "summary.json").unlink()
    with ReplayMemory(run / "replay.db") as memory:
        stored = {(memory.get(i).sequence, memory.get(i).frame_index) for i in memory.ids()}
    # without the model sizes of --set: the run's model.json holds those its frames have
    unsized = [a for s in TINY if not s.startswith("model.") for a in ("--set", s)]
    args = ["stream", SOURCE, "--stop", "16", "--resume", str(run), "--lockstep", "1"]
    with caplog.at_level(logging.WARNING):
        result = runner.invoke(app, [*args, *unsized])
    assert result.exit_code == 0, result.output
    said = f"--resume {run / 'model.json'}: using the model architecture"
    assert any(said in r.message for r in caplog.records)
    said = [r.message for r in caplog.records if f"{run / CHECKPOINT_NAME} does not" in r.message]
    assert said and "keeps the 12 frames" in said[0]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["already_stored"] == 12 and summary["frames"] == 4
    assert summary["trainer_steps"] > 0 and (run / CHECKPOINT_NAME).is_file()
    with ReplayMemory(run / "replay.db") as memory:
        now = [(memory.get(i).sequence, memory.get(i).frame_index) for i in memory.ids()]
    assert stored < set(now) and len(now) == len(set(now))


def test_resume_drops_cached_features_newer_than_the_weights_it_resumes(tmp_path):
    run = tmp_path / "run"
    _stream(tiny("online.lockstep=1", "online.lockstep_encoder=0.5"), run, frames=12)
    (run / CHECKPOINT_NAME).unlink()
    with ReplayMemory(run / "replay.db") as memory:
        assert memory.derived_count(1) > 0
        kept = memory.derived_count(0) - memory.derived_count(1)
        trainer = OnlineTrainer(tiny(), memory, run, resume=True)
        assert trainer.encoder_steps == 0 and memory.derived_count(1) == 0
        assert memory.derived_count(0) == kept  # the init encoder's features stay valid


# --- a signal ends a stream between two frames (smaller point) --------------------------


def test_a_signal_inside_a_push_ends_the_stream_after_that_frame(tmp_path, monkeypatch):
    calls = []

    def interrupted_step(self) -> None:
        calls.append(1)
        if len(calls) == 10:  # inside the push of a frame, after its score was counted
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(OnlineTrainer, "lockstep_frame", interrupted_step)
    before = signal.getsignal(signal.SIGINT)
    run = tmp_path / "run"
    result = runner.invoke(
        app, ["stream", SOURCE, "--stop", "20", "--out", str(run), "--lockstep", "1", *SETS]
    )
    assert result.exit_code == 0, result.output
    summary = json.loads((run / "summary.json").read_text())
    assert summary["interrupted"] == "SIGINT" and summary["frames"] == 10
    assert sum(s["frames"] for s in summary["prequential"]["segments"]) == 10
    assert signal.getsignal(signal.SIGINT) is before  # handed back


# --- label never mixes two label sets (row 3) -------------------------------------------


def _label(out: Path, stop: int, *extra: str):
    args = ["label", SOURCE, "--stop", str(stop), "--out", str(out), *SETS, *extra]
    return runner.invoke(app, args)


def test_label_refuses_a_label_set_or_a_run_unless_told_to_replace_the_set(tmp_path):
    from online_trav.labelset import LabelSet

    labels = tmp_path / "labels"
    assert _label(labels, 10, "--viz", f"save:{labels / 'label.rrd'}").exit_code == 0
    first = sorted(p.name for p in (labels / "images").iterdir())
    again = _label(labels, 14)
    assert again.exit_code == 2 and "Traceback" not in again.output
    assert f"error: --out {labels} already holds a label set" in again.output
    assert "--overwrite" in again.output
    assert sorted(p.name for p in (labels / "images").iterdir()) == first
    replaced = _label(labels, 12, "--overwrite")
    assert replaced.exit_code == 0, replaced.output
    kept = LabelSet(labels)
    images = sorted(p.name for p in (labels / "images").iterdir())
    assert len(kept) == len(images) == kept.summary["count"] and images != first
    run = tmp_path / "run"
    _stream(tiny("online.lockstep=1"), run, frames=4)
    before = (run / "summary.json").read_text()
    into_run = _label(run, 6, "--overwrite")
    assert into_run.exit_code == 2 and f"--out {run} holds a stream run" in into_run.output
    assert (run / "summary.json").read_text() == before and not (run / "images").exists()


def test_a_label_set_with_masks_its_summary_does_not_list_is_refused(tmp_path):
    from toy_world import toy_labelset

    from online_trav.labelset import LabelSet

    labels = toy_labelset(tmp_path / "labels", count=3, seed=0)
    (labels / "labels" / "000099.png").write_bytes((labels / "labels" / "000000.png").read_bytes())
    with pytest.raises(ValueError, match="1 of 4 masks are not listed in summary.json"):
        LabelSet(labels)


# --- SIGKILL before the first checkpoint: every frame stored once ----------------------


def test_a_stream_killed_before_its_first_checkpoint_resumes_to_every_frame_once(tmp_path):
    from test_online import _cli, _wait_for_replay

    run, stop = tmp_path / "run", 24  # the whole of SOURCE
    args = ["--stop", str(stop), "--lockstep", "1", *SETS, "--set", "online.eval_save_every=2",
            "--set", "online.checkpoint_every_s=600"]
    first = subprocess.Popen(
        _cli("stream", SOURCE, "--out", str(run), *args), stderr=subprocess.DEVNULL
    )
    _wait_for_replay(run, 1)  # labels start after the horizon, long before a checkpoint
    first.kill()
    first.wait()
    with ReplayMemory(run / "replay.db") as memory:
        stored = len(memory)
    assert 0 < stored < stop and not (run / CHECKPOINT_NAME).exists()
    last = subprocess.run(
        _cli("stream", SOURCE, "--resume", str(run), *args), capture_output=True, text=True
    )
    assert last.returncode == 0, last.stderr
    assert "does not exist (the run stopped before its first checkpoint)" in last.stderr
    with ReplayMemory(run / "replay.db") as memory:
        keys = [(i.sequence, i.frame_index) for i in map(memory.get, memory.ids())]
    assert sorted(k[1] for k in keys) == list(range(stop))  # every frame, each once
    summary = json.loads((run / "summary.json").read_text())
    assert summary["already_stored"] + summary["frames"] == stop
    # the figures cover the whole run: the killed session's frames came back from
    # prequential.npz, and those it scored after its last save were scored again, once
    segments = summary["prequential"]["segments"]  # SOURCE: two conditions, 12 frames each
    assert [(s["condition"], s["frames"]) for s in segments] == [("unpaved", 12), ("snowy", 12)]
