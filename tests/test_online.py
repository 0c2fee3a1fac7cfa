"""Online learning: the session pushed frames from a source, lockstep reproducibility,
trainer failure, SIGTERM and SIGKILL of a streaming process, --resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from online_trav.config import load_config
from online_trav.learning.checkpoint import load_model
from online_trav.model import TravModel
from online_trav.online.predictor import Predictor
from online_trav.online.run_folder import CHECKPOINT_NAME
from online_trav.online.session import Session
from online_trav.online.snapshots import SnapshotBoard, SnapshotInfo
from online_trav.online.stats import index_runs
from online_trav.online.trainer import TrainerError
from online_trav.sources import open_source
from replay import ReplayMemory

TINY = [
    "model.image_height=32",
    "model.output_stride=8",
    "model.feature_dim=8",
    "model.pyramid_channels=8",
    "model.flow_blocks=2",
    "model.prototypes=8",
    "model.contrastive_hidden=8",
    "model.contrastive_dim=8",
    "augment.crop_size=32",
    "online.batch_size=2",
    "online.min_frames=2",
    "online.snapshot_every_steps=1",
    "online.guard_frames=0",  # the guard's own tests turn it on
    "online.encoder_first_steps=0",  # the schedule's own test turns it on
    "labeling.stride=1",  # every frame labeled, as the counts below expect
    "labeling.horizon=8",
    "synthetic.camera.height=48",
    "synthetic.camera.width=128",
    "synthetic.lidar.beams=16",
    "synthetic.lidar.azimuth_steps=512",
    "evaluation.heldout_frames=0",  # the held-out test turns it on
]
SOURCE = "synthetic:unpaved,snowy@12"


def tiny(*extra: str):
    return load_config(None, [*TINY, *extra])


def _stream(config, run_dir, frames=24, source=SOURCE):
    session = Session(config, run_dir)
    predictions = [session.push(f) for f in open_source(source, config, stop=frames)]
    return predictions, session.close()


def test_session_predicts_labels_and_learns_in_lockstep(tmp_path):
    predictions, summary = _stream(tiny("online.lockstep=1"), tmp_path / "run")
    assert summary["frames"] == 24 and summary["labeled"] == 24
    # labels start after the horizon (8 frames); training once 2 are in: frames 9..23, a
    # head step each, and the encoder step that 0.05 a frame adds up to by frame 19
    assert (summary["head_steps"], summary["encoder_steps"]) == (15, 1)
    assert summary["trainer_steps"] == 16 and summary["model_version"] == 16
    first, last = predictions[0], predictions[-1]
    assert first.score.shape == (48, 128) and 0 <= first.score.min() <= first.score.max() <= 1
    assert first.model_version == 0 and last.model_version > 0
    versions = [p.model_version for p in predictions]
    assert versions == sorted(versions)  # each frame records the weights that scored it
    pre = summary["prequential"]
    assert [s["condition"] for s in pre["segments"]] == ["unpaved", "snowy"]
    assert pre["segments"][1]["start"] == 12 and "auroc" in pre["overall"]
    assert Path(summary["prequential_plot"]).stat().st_size > 5000
    with ReplayMemory(tmp_path / "run" / "replay.db") as memory:
        assert len(memory) == 24
        item = memory.get(memory.ids()[0])
        assert item.image.shape[0] == 32 and set(np.unique(item.mask)) <= {0, 1, 255}
    # where the foreground's time goes, stage by stage (tools/bench_online.py reports it)
    stages = summary["foreground_ms"]
    parts = (
        "predict", "evaluate", "mapping", "odometry", "labeling", "replay", "lockstep", "viewer"
    )
    assert set(stages) == {*parts, "bookkeeping", "total"}  # lockstep: bookkeeping inline
    assert stages["predict"]["p50"] > 0 and stages["lockstep"]["p95"] > 0
    assert stages["total"]["p50"] >= max(stages[k]["p50"] for k in parts)


def test_lockstep_runs_are_reproducible(tmp_path):
    config = tiny("online.lockstep=2")
    a, _ = _stream(config, tmp_path / "a", frames=14)
    b, _ = _stream(config, tmp_path / "b", frames=14)
    np.testing.assert_array_equal(a[-1].score, b[-1].score)
    assert a[-1].model_version == b[-1].model_version > 0


def test_published_snapshot_is_a_frozen_copy_ready_to_score():
    model = TravModel(tiny().model)
    board = SnapshotBoard()
    board.publish(model, SnapshotInfo(version=3, head_steps=7, encoder_steps=2))
    info, snapshot = board.newest(than=0)
    assert info == SnapshotInfo(3, 7, 2) and board.newest(than=3) == (None, None)
    assert snapshot is not model and not snapshot.training
    assert not any(p.requires_grad for p in snapshot.parameters())
    kept = [p.clone() for p in snapshot.parameters()]
    with torch.no_grad():
        for p in model.parameters():
            p.add_(1.0)  # later training steps must not reach the published copy
    assert all(torch.equal(a, b) for a, b in zip(kept, snapshot.parameters(), strict=True))
    image = np.zeros((48, 128, 3), np.uint8)
    with torch.inference_mode():
        assert snapshot.score(image).shape == (1, 48, 128)


def test_a_publish_after_head_steps_copies_the_heads_and_shares_the_encoder():
    config = tiny("model.local_share=0.5")  # a score that reads the encoder and the heads
    model = TravModel(config.model)
    board = SnapshotBoard()
    board.publish(model, SnapshotInfo(version=1))
    first = board.newest(than=-1)[1]
    with torch.no_grad():
        for p in model.head_parameters():
            p.mul_(1.5)  # what head steps move
    board.publish(model, SnapshotInfo(version=2), changed=model.is_head)
    second = board.newest(than=-1)[1]
    assert second is not first and second.backbone is first.backbone
    assert second.local is not first.local and second.flow is not first.flow
    assert not second.local.training and not any(p.requires_grad for p in second.parameters())
    whole = SnapshotBoard()
    whole.publish(model, SnapshotInfo(version=2))
    image = np.random.default_rng(0).integers(0, 255, (48, 128, 3), dtype=np.uint8)
    with torch.inference_mode():
        expected = whole.newest(than=-1)[1].score(image)
        np.testing.assert_allclose(second.score(image), expected, atol=1e-6)
        assert not torch.allclose(first.score(image), expected, atol=1e-4)


def test_a_score_of_the_branch_alone_runs_no_encoder():
    # model.local_share 1 (the default): the published score reads no cell, so the
    # predictor runs the branch alone, keeps no features and traces nothing
    model = TravModel(tiny().model)
    board = SnapshotBoard()
    board.publish(model, SnapshotInfo(version=1))
    image = np.random.default_rng(0).integers(0, 255, (48, 128, 3), dtype=np.uint8)
    with torch.inference_mode():
        expected = board.newest(than=-1)[1].score_with_features(image)[0][0].numpy()
    predictor = Predictor(board)
    snapshot_model = board.newest(than=-1)[1]

    def no_encoder(*args):
        raise AssertionError("the encoder ran")

    snapshot_model.backbone.forward = no_encoder
    scored = predictor.predict(image)
    assert scored.features is None and predictor.cells is None
    np.testing.assert_allclose(scored.score, expected, atol=1e-5)


def test_the_traced_predictor_scores_as_the_model_and_takes_each_new_snapshot():
    config = tiny("model.local_share=0.5")  # a blend: the score reads the cells
    model = TravModel(config.model)
    board = SnapshotBoard()
    board.publish(model, SnapshotInfo(version=1))
    traced, eager = Predictor(board), Predictor(board, traced=False)
    image = np.random.default_rng(0).integers(0, 255, (48, 128, 3), dtype=np.uint8)

    def eager_scores() -> tuple[np.ndarray, np.ndarray]:
        with torch.inference_mode():
            score, features = board.newest(than=-1)[1].score_with_features(image)
        return score[0].numpy(), features[0].numpy()

    first = traced.predict(image)
    assert traced.cells is not None and eager.predict(image).info.version == 1
    assert eager.cells is None  # it scores eagerly though the board is traced
    np.testing.assert_allclose(first.score, eager_scores()[0], atol=1e-5)
    with torch.no_grad():
        for p in model.parameters():
            p.mul_(1.5)  # other weights
    board.publish(model, SnapshotInfo(version=2))
    second = traced.predict(image)
    assert second.info.version == 2 and not np.allclose(second.score, first.score)
    score, features = eager_scores()
    np.testing.assert_allclose(second.score, score, atol=1e-5)
    np.testing.assert_allclose(second.features, features, atol=1e-2)  # float16 there
    # the graph being scored with is never reloaded: a publish loads the other one
    newer = []

    def lease_newest() -> None:
        with board.lease() as snapshot:
            newer.append(snapshot)

    with board.lease() as leased:
        board.publish(model, SnapshotInfo(version=3))
        reader = threading.Thread(target=lease_newest)
        reader.start()
        reader.join(timeout=10)  # would wait for ever on the leased graph
        assert newer and newer[0].cells is not leased.cells and newer[0].info.version == 3


def test_warm_up_traces_before_the_first_frame_and_the_setting_turns_it_off(tmp_path):
    frame = next(iter(open_source(SOURCE, tiny(), stop=1)))
    for traced in (True, False):
        # a blend reads the cells: the traced graph is what scores them
        config = tiny(f"online.traced_predictor={traced}", "model.local_share=0.5")
        session = Session(config, tmp_path / str(traced))
        try:
            session.warm_up(frame)  # what stream does before the sensor clock starts
            assert bool(session.predictor.board._graphs) == traced  # before any push
            session.push(frame)
            assert (session.predictor.cells is not None) == traced
        finally:
            session.close()


def test_the_baselines_score_eagerly():
    config = tiny("model.method=autoencoder")
    board = SnapshotBoard()
    board.publish(TravModel(config.model), SnapshotInfo(version=1))
    predictor = Predictor(board)
    scored = predictor.predict(np.zeros((48, 128, 3), np.uint8))
    assert predictor.cells is None and scored.score.shape == (48, 128)


def _first_weight(model: torch.nn.Module) -> torch.Tensor:
    """The prototypes: both kinds of step move them."""
    return model.prototypes.weight.detach().clone()


def test_predictor_scores_with_the_running_average_of_the_weights(tmp_path):
    config = tiny("online.lockstep=1", "model.local_weight=0")  # head steps: the cell heads
    session = Session(config, tmp_path / "run")
    for frame in open_source(SOURCE, config, stop=16):
        session.push(frame)
    trainer = session.trainer
    assert trainer.average.updates == trainer.steps > 0
    average = _first_weight(trainer.average.model)
    _, published = trainer.board.newest(than=-1)  # the next frame's predictor takes it
    assert torch.equal(_first_weight(published), average)
    assert not torch.equal(_first_weight(trainer.model), average)
    session.close()
    model, _ = load_model(tmp_path / "run" / CHECKPOINT_NAME)
    assert torch.equal(_first_weight(model), average)  # eval and compare score the average
    resumed = Session(config, tmp_path / "run", resume=True)
    assert resumed.trainer.average.updates == trainer.steps
    assert torch.equal(_first_weight(resumed.trainer.average.model), average)
    resumed.close()
    off = Session(tiny("online.lockstep=1", "online.average_decay=0"), tmp_path / "off")
    assert off.trainer.average is None and off.trainer.scoring_model is off.trainer.model
    off.close()


def test_background_trainer_runs_beside_the_foreground(tmp_path):
    config = tiny("online.background_bookkeeping=true")
    session = Session(config, tmp_path / "run")
    predictions = []
    for frame in open_source(SOURCE, config, stop=20):
        predictions.append(session.push(frame))
        time.sleep(0.05)  # give the trainer thread time, as a sensor rate would
    session.drain()  # every pushed frame's bookkeeping is done, before close flushes
    assert session.stats.frames == session.stats.posed == 20
    summary = session.close()
    assert summary["trainer_steps"] > 0 and summary["lockstep"] is None
    assert (tmp_path / "run" / "online_checkpoint.pt").is_file()
    # odometry, labels and replay ran on the bookkeeping thread, every frame of them
    assert all(p.pose is None and p.score is not None for p in predictions)
    assert summary["posed"] == summary["labeled"] == summary["replay_frames"] == 20
    stages = summary["foreground_ms"]
    assert stages["bookkeeping"]["p50"] >= stages["odometry"]["p50"] > 0
    # a frame settles once its bookkeeping is done, which is after it was scored
    assert summary["settle_ms"]["p50"] >= stages["bookkeeping"]["p50"]
    # the real-time factor counts from the first frame to the last, not start-up and flush
    sensor = 19 / config.synthetic.rate_hz
    assert 0 < summary["stream_s"] < summary["wall_s"]
    assert summary["realtime_factor"] == pytest.approx(sensor / summary["stream_s"], abs=1e-3)


def test_auto_pacing_takes_the_foreground_off_the_trainer_only_in_real_time(tmp_path):
    config = tiny("online.read_ahead=2")
    assert config.online.background_bookkeeping == "auto"
    live = Session(config, tmp_path / "live", realtime=True)
    fast = Session(config, tmp_path / "fast")
    try:
        assert live._odometer is not None and fast._odometer is None
        assert live.config.online.trainer_nice == 19 and fast.config.online.trainer_nice == 0
        assert live.config.online.background_nice == 10 and fast.config.online.background_nice == 0
        if sys.platform.startswith("linux"):  # the helpers really run nicer
            base = os.getpriority(os.PRIO_PROCESS, 0)
            for worker in (live._odometer, live._bookkeeper):
                worker.submit(lambda: None)  # the thread has started and reniced itself
                worker._queue.join()
                niceness = os.getpriority(os.PRIO_PROCESS, worker._thread.native_id)
                assert niceness == min(19, base + 10)
        # what the user set is kept either way
        assert live.config.online.read_ahead == fast.config.online.read_ahead == 2
    finally:
        live.close()
        fast.close()
    with pytest.raises(ValueError, match="online.trainer_nice"):
        tiny("online.trainer_nice=20")


def test_a_failure_on_the_bookkeeping_thread_stops_the_stream_with_that_error(tmp_path):
    config = tiny("online.background_bookkeeping=true", "online.min_frames=1000")
    session = Session(config, tmp_path / "run")

    def broken(labeled):
        if labeled:
            raise RuntimeError("disk on fire")  # an OSError goes through as it is

    session._remember = broken
    with pytest.raises(RuntimeError, match="odometry failed: background bookkeeping.*disk on fire"):
        for frame in open_source(SOURCE, config, stop=40):
            session.push(frame)
        session.close()


def test_bookkeeping_off_the_score_path_labels_as_inline(tmp_path):
    """The bookkeeping thread sees the same frames in the same order: same poses, same
    labels in the replay memory as when it runs inside push."""
    memories = []
    for name, background in (("inline", "false"), ("thread", "true")):
        config = tiny(f"online.background_bookkeeping={background}", "online.min_frames=1000")
        summary = _stream(config, tmp_path / name, frames=16)[1]
        assert summary["labeled"] == 16
        with ReplayMemory(tmp_path / name / "replay.db") as memory:
            memories.append([memory.get(i).mask for i in memory.ids()])
        memories[-1].append(np.array(summary["final_position_m"]))
    assert all(np.array_equal(a, b) for a, b in zip(*memories, strict=True))


def test_trainer_exception_stops_the_stream_with_that_error(tmp_path, monkeypatch):
    config = tiny()
    session = Session(config, tmp_path / "run")

    def broken(*args, **kwargs):
        raise RuntimeError("disk on fire")

    # at local_share 1 every step is a head step of the local branch
    monkeypatch.setattr("online_trav.online.trainer.local_loss", broken)
    with pytest.raises(TrainerError, match="disk on fire"):
        for frame in open_source(SOURCE, config, stop=30):
            session.push(frame)
            time.sleep(0.05)
    session.trainer._stop.set()


def test_image_only_sources_learn_from_corridor_labels(tmp_path):
    config = tiny("online.lockstep=1")
    session = Session(config, tmp_path / "run")
    for frame in open_source(SOURCE, config, stop=6):
        frame.scan = None  # as an image folder would give
        session.push(frame)
    summary = session.close()
    assert summary["labeled"] == 6 and summary["trainer_steps"] >= 4


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "online_trav.cli", *args]


def _wait_for(path: Path, timeout: float = 180) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert path.exists(), f"{path} did not appear within {timeout} s"


def _wait_for_replay(run: Path, frames: int, timeout: float = 180) -> None:
    """Until the streaming process has committed ``frames`` labeled frames."""
    _wait_for(run / "replay.db", timeout)
    deadline = time.monotonic() + timeout
    with ReplayMemory(run / "replay.db") as memory:
        while len(memory) < frames and time.monotonic() < deadline:
            time.sleep(0.2)
        assert len(memory) >= frames, f"the stream committed {len(memory)} of {frames} frames"


def test_sigterm_ends_cleanly_with_a_final_checkpoint(tmp_path):
    run = tmp_path / "run"
    sets = [a for s in TINY for a in ("--set", s)]
    proc = subprocess.Popen(
        _cli("stream", SOURCE.replace("@12", "@400"), "--out", str(run), *sets),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _wait_for_replay(run, 3)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    summary = json.loads((run / "summary.json").read_text())
    assert summary["interrupted"] == "SIGTERM" and summary["frames"] > 0
    assert (run / "online_checkpoint.pt").is_file()


def test_sigkill_keeps_committed_frames_and_resume_continues(tmp_path):
    run = tmp_path / "run"
    sets = [a for s in [*TINY, "online.checkpoint_every_s=1"] for a in ("--set", s)]
    proc = subprocess.Popen(
        _cli("stream", SOURCE.replace("@12", "@400"), "--out", str(run), "--lockstep", "1", *sets),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    _wait_for(run / "online_checkpoint.pt")
    _wait_for_replay(run, 5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    with ReplayMemory(run / "replay.db") as memory:
        committed = len(memory)
        ids = memory.ids()
        assert committed > 0 and all(memory.get(i).image.shape[0] == 32 for i in ids)
    state = torch.load(run / "online_checkpoint.pt", weights_only=False)
    steps_before = state["head_steps"] + state["encoder_steps"]
    resumed = subprocess.run(
        _cli("stream", SOURCE, "--resume", str(run), "--stop", "6", "--lockstep", "1", *sets),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert resumed.returncode == 0, resumed.stderr
    summary = json.loads((run / "summary.json").read_text())
    assert summary["trainer_steps"] >= steps_before + 6
    with ReplayMemory(run / "replay.db") as memory:
        assert len(memory) >= min(committed + 6, 600)
        assert set(ids) <= set(memory.ids()) or len(memory) == 600


def test_compare_scores_online_and_offline_on_the_same_frames(tmp_path):
    from typer.testing import CliRunner

    from online_trav.cli import app
    from online_trav.learning.offline import train_offline

    sys.path.insert(0, str(Path(__file__).parent))
    from toy_world import toy_labelset

    config = tiny(
        "online.lockstep=1", "train.epochs=1", "train.batch_size=2", "train.max_minutes=null"
    )
    _stream(config, tmp_path / "run", frames=12, source="synthetic:unpaved,snowy@6")
    labels = toy_labelset(tmp_path / "labels", count=4, seed=0)
    offline = train_offline(labels, config, tmp_path / "offline")["checkpoint"]
    frozen = Session(config, tmp_path / "frozen", learn=False, init=Path(offline))
    for frame in open_source("synthetic:unpaved,snowy@6", config, stop=12):
        frozen.push(frame)
    frozen.close()
    sets = [a for s in TINY for a in ("--set", s)]
    result = CliRunner().invoke(
        app,
        [
            "compare",
            "synthetic:unpaved,snowy@6",
            "--stop",
            "12",
            "--online",
            str(tmp_path / "run"),
            "--online",
            str(tmp_path / "frozen"),
            "--offline",
            offline,
            "--out",
            str(tmp_path / "cmp"),
            *sets,
        ],
    )
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "cmp" / "summary.json").read_text())
    assert set(summary["conditions"]) == {"all", "unpaved", "snowy"}
    row = summary["conditions"]["snowy"]
    priors = {"row prior", "position prior", "label prior"}
    assert set(row) == {"run", "frozen", "offline", *priors}
    assert 0 <= row["run"]["auroc"] <= 1 and row["run"]["auroc"] != row["offline"]["auroc"]
    assert row["frozen"] == row["offline"]  # a frozen run is scored with its init weights
    assert 0 <= row["run"]["within_row_auroc"] <= 1 and row["row prior"]["within_row_auroc"] == 0.5
    assert 0 <= summary["conditions"]["all"]["run"]["position_free_auroc"] <= 1
    assert {row[p]["position_free_auroc"] for p in priors} == {0.5}  # position alone
    assert summary["label_prior_labels"] == str(tmp_path / "run")  # its replay memory
    segments = summary["prequential_segments"]
    assert set(segments) == {"run", "frozen"}
    assert [s["segment"] for s in segments["run"]] == ["unpaved@0", "snowy@6"]
    assert "recovery_to_tail_frames" in segments["frozen"][1]
    assert 0 <= segments["run"][1]["within_row_auroc"] <= 1
    assert segments["run"][1]["reference"]["within_row_auroc"] == 0.5
    assert (tmp_path / "cmp" / "compare.png").stat().st_size > 5000
    assert "snowy@6" in result.output and "final weights" in result.output
    assert "in-row" in result.output and "in-row100" in result.output
    assert "pos-free" in result.output and "label prior: the labels of" in result.output
    assert "best_tail_within_row_auroc" in segments["run"][0]  # the stability measure


def test_compare_shows_a_dash_for_runs_from_before_the_within_row_auroc(tmp_path):
    from online_trav.experiments.compare import (
        compare_runs,
        format_table,
        label_prior_source,
        scorer_names,
    )

    tail = {"frames": 5, "auroc": 0.8, "maxf": 0.7, "ap": 0.6}
    segment = {"condition": "a", "start": 0, "tail": {**tail, "reference": tail}}
    (tmp_path / "old").mkdir()
    summary = {"prequential": {"segments": [segment]}}
    (tmp_path / "old" / "summary.json").write_text(json.dumps(summary))
    result = compare_runs([tmp_path / "old"], [], None, tiny())
    row = result["prequential_segments"]["old"][0]
    assert row["within_row_auroc"] is None and row["auroc"] == 0.8
    line = format_table(result).splitlines()[-1]
    assert line.split()[2:6] == ["0.800", "-", "-", "0.700"]  # nor position-free
    # a run without stored labels makes no label prior; labels asked for must be there
    assert label_prior_source(scorer_names([tmp_path / "old"], [])) is None
    with pytest.raises(ValueError, match="no training labels found"):
        label_prior_source({}, tmp_path / "old")


def test_stale_frames_are_labeled_but_not_scored(tmp_path):
    config = tiny("online.lockstep=1")
    session = Session(config, tmp_path / "run")
    results = [
        session.push(f, predict=f.index % 2 == 0) for f in open_source(SOURCE, config, stop=4)
    ]
    assert [r.score is None for r in results] == [False, True, False, True]
    assert len(session.stats.latencies_ms) == 2  # skipped frames have no latency
    summary = session.close()
    assert summary["skipped_predictions"] == 2 and summary["latency_ms"]["p50"] > 0
    assert summary["skipped_prediction_frames"] == [[1, 1], [3, 3]]  # which, as runs
    assert index_runs([4, 5, 6, 9, 11, 12]) == [[4, 6], [9, 9], [11, 12]]
    assert summary["labeled"] == 4


def test_resume_goes_on_after_the_frames_already_stored(tmp_path):
    from typer.testing import CliRunner

    from online_trav.cli import app

    run = tmp_path / "run"
    sets = [a for s in TINY for a in ("--set", s)]
    first = CliRunner().invoke(
        app, ["stream", SOURCE, "--stop", "14", "--out", str(run), "--lockstep", "1", *sets]
    )
    assert first.exit_code == 0, first.output
    with ReplayMemory(run / "replay.db") as memory:
        before = len(memory)
        stored = memory.last_frame_index(memory.get(memory.ids()[0]).sequence)
    again = CliRunner().invoke(
        app, ["stream", SOURCE, "--stop", "20", "--resume", str(run), "--lockstep", "1", *sets]
    )
    assert again.exit_code == 0, again.output
    summary = json.loads((run / "summary.json").read_text())
    assert summary["already_stored"] == stored + 1 and summary["frames"] == 19 - stored
    with ReplayMemory(run / "replay.db") as memory:
        keys = [(item.sequence, item.frame_index) for item in map(memory.get, memory.ids())]
    assert len(keys) == len(set(keys)) and len(keys) > before  # nothing stored twice
    # nothing left to add, and without the model sizes of --set: the checkpoint's
    # architecture is taken (it was a size-mismatch traceback) and no summary is lost
    unsized = [a for s in TINY if not s.startswith("model.f") for a in ("--set", s)]
    last = CliRunner().invoke(
        app, ["stream", SOURCE, "--stop", "20", "--resume", str(run), "--lockstep", "1", *unsized]
    )
    assert last.exit_code == 0, last.output
    kept = json.loads((run / "summary.json").read_text())
    assert [s["frames"] for s in kept["sessions"]] == [14, 19 - stored, 0]
    assert kept["frames"] == 19 - stored and kept["prequential"] == summary["prequential"]


# --- provisional labels (issue 25, point 2) ---------------------------------------------

# a blend (local_share below 1) reads the cells, so the predictor keeps each frame's features
EARLY = ["online.lockstep=1", "online.lockstep_encoder=0", "labeling.horizon=14",
         "labeling.provisional_horizon=9", "model.local_share=0.5"]


def _stored(run: Path) -> list:
    """(frame index, provisional, derived version, features, cells, mask) of every row."""
    from replay.record import decode_arrays

    with ReplayMemory(run / "replay.db") as memory:
        rows = []
        for frame_id in memory.ids():
            item = memory.get(frame_id)
            derived = memory._db.execute(
                "SELECT version, arrays FROM derived WHERE frame_id = ?", (frame_id,)
            ).fetchone()
            arrays = decode_arrays(derived[1]) if derived else {}
            rows.append((item.frame_index, item.provisional, derived and derived[0],
                         arrays.get("features"), arrays.get("cells"), item.mask))
    return rows


def test_provisional_labels_come_after_the_short_horizon_and_the_final_ones_replace_them(
    tmp_path,
):
    from online_trav.model.loss import cell_labels

    run = tmp_path / "run"
    session = Session(tiny(*EARLY), run)
    frames = list(open_source(SOURCE, session.config, stop=24))
    for frame in frames[:10]:
        session.push(frame)
    rows = _stored(run)  # frame 0 has 9 later frames: its provisional label, with features
    assert [(r[0], r[1]) for r in rows] == [(0, True)] and rows[0][3] is not None
    early = rows[0]
    for frame in frames[10:18]:
        session.push(frame)
    rows = _stored(run)  # frames 0..3 final (14 later frames), 4..8 provisional
    assert [(r[0], r[1]) for r in rows] == [(i, i > 3) for i in range(9)]
    final = rows[0]
    assert final[2] == early[2] and np.array_equal(final[3], early[3])  # features kept
    assert (final[5] == 1).sum() > (early[5] == 1).sum() > 0  # the full horizon labels more
    for frame in frames[18:]:
        session.push(frame)
    summary = session.close()
    rows = _stored(run)
    assert [r[0] for r in rows] == list(range(24)) and not any(r[1] for r in rows)
    for index, _, _, features, cells, mask in rows:  # every frame's cells are its label's
        grid = tuple(features.shape[-2:])
        expected = cell_labels(torch.from_numpy(mask)[None], grid)[0].numpy()
        np.testing.assert_array_equal(cells, expected, err_msg=f"frame {index}")
    assert summary["labeled"] == 24 and summary["provisional_labels"] == 15
    assert summary["replay_frames"] == 24
    with ReplayMemory(run / "replay.db") as memory:
        assert memory.seen == 24  # a replacement is not a new frame
    # off: the labels of before, final only (the default horizon, 20, is not below 8)
    off = Session(tiny("online.lockstep=1"), tmp_path / "off")
    counts = [off.push(f).labeled for f in frames[:12]]
    assert counts == [0] * 8 + [1] * 4 and off.stats.provisional_labels == 0
    assert off.close()["provisional_labels"] == 0
    assert [(r[0], r[1]) for r in _stored(tmp_path / "off")] == [(i, False) for i in range(12)]


def test_resume_gives_frames_that_had_only_provisional_labels_their_final_ones(tmp_path):
    from typer.testing import CliRunner

    from online_trav.cli import app

    run = tmp_path / "run"
    session = Session(tiny(*EARLY), run)
    for frame in open_source(SOURCE, session.config, stop=20):
        session.push(frame)
    # killed: no flush, no checkpoint; frames 0..5 final, 6..10 provisional only
    session.replay.close()
    session.odometry.close()
    assert [(r[0], r[1]) for r in _stored(run)] == [(i, i > 5) for i in range(11)]
    sets = [a for s in [*TINY, *EARLY[2:]] for a in ("--set", s)]
    resumed = CliRunner().invoke(
        app, ["stream", SOURCE, "--resume", str(run), "--lockstep", "1", *sets]
    )
    assert resumed.exit_code == 0, resumed.output
    summary = json.loads((run / "summary.json").read_text())
    assert summary["already_stored"] == 6 and summary["frames"] == 18  # from frame 6 on
    rows = _stored(run)
    assert [r[0] for r in rows] == list(range(24))  # every frame once, in its own place
    assert not any(r[1] for r in rows) and all(r[3] is not None for r in rows)
    with ReplayMemory(run / "replay.db") as memory:
        assert memory.seen == 24 and memory.provisional_count() == 0


def test_stream_scores_its_final_model_on_held_out_frames_beside_the_priors(tmp_path):
    """A synthetic stream is scored afterwards on the next seed's frames, spread over the
    span it drove, with every figure and the three position priors; ``none`` skips it."""
    from typer.testing import CliRunner

    from online_trav.cli import app
    from online_trav.experiments.heldout import heldout_spec

    assert heldout_spec("synthetic:unpaved@8?seed=4", None) == "synthetic:unpaved@8?seed=5"
    assert heldout_spec("synthetic:unpaved", "none") is None
    assert heldout_spec("kitti:/drive", None) is None
    sets = [a for s in [*TINY, "evaluation.heldout_frames=3"] for a in ("--set", s)]
    run = tmp_path / "run"
    result = CliRunner().invoke(
        app, ["stream", "synthetic:unpaved", "--stop", "12", "--lockstep", "1", "--out",
              str(run), *sets],
    )
    assert result.exit_code == 0, result.output
    heldout = json.loads((run / "summary.json").read_text())["heldout"]
    assert heldout["frames"] == 3 and "seed=1" in heldout["frames_spec"]
    assert "stride 4" in heldout["frames_spec"]
    for key in ("auroc", "within_row_auroc", "position_free_auroc"):
        assert 0.0 <= heldout[key] <= 1.0
    assert heldout["position_prior"]["position_free_auroc"] == 0.5
    assert heldout["label_position_prior"]["position_free_auroc"] == 0.5
    bad = CliRunner().invoke(
        app, ["stream", "synthetic:unpaved", "--stop", "2", "--heldout", "nope:x", "--out",
              str(tmp_path / "bad"), *sets],
    )
    assert bad.exit_code == 2 and "nope" in bad.output


def test_the_board_scores_a_branch_alone_on_onnx_runtime_as_torch_does():
    """With ``online.predictor_runtime`` onnxruntime, a snapshot whose score is the local
    branch's alone carries the branch on ONNX Runtime and the predictor scores with it,
    within 1e-3 of torch; a score that reads the encoder keeps torch's."""
    config = tiny()
    model = TravModel(config.model)
    onnx, plain = SnapshotBoard("onnxruntime"), SnapshotBoard("torch")
    for board in (onnx, plain):
        board.publish(model, SnapshotInfo(version=1))
    image = np.random.default_rng(0).integers(0, 255, (48, 128, 3), dtype=np.uint8)
    with onnx.lease() as snapshot:
        assert snapshot.branch is not None
    with plain.lease() as snapshot:
        assert snapshot.branch is None
    scores = [Predictor(board, traced=False).predict(image).score for board in (onnx, plain)]
    assert scores[0].shape == (48, 128)
    assert np.abs(scores[0] - scores[1]).max() < 1e-3
    both = SnapshotBoard("onnxruntime")
    both.publish(TravModel(tiny("model.local_share=0.5").model), SnapshotInfo(version=1))
    with both.lease() as snapshot:
        assert snapshot.branch is None
    with pytest.raises(ValueError, match="unknown predictor runtime 'onnx'"):
        SnapshotBoard("onnx")
