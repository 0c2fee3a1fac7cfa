"""Two-speed online learning: cached features, the three adapt modes, warm start, lockstep
with both rates, and replay memories written before features were cached."""

from __future__ import annotations

import sqlite3
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from online_trav.learning.checkpoint import load_model
from online_trav.learning.offline import train_offline
from online_trav.online.features import CELLS, FEATURES
from online_trav.online.run_folder import CHECKPOINT_NAME
from online_trav.online.session import Session
from online_trav.sources import open_source
from replay import ReplayMemory

sys.path.insert(0, str(Path(__file__).parent))
from test_online import SOURCE, tiny  # noqa: E402
from toy_world import toy_labelset  # noqa: E402


def _drive(config, run_dir, frames=20, **session_args):
    session = Session(config, run_dir, **session_args)
    predictions = [session.push(f) for f in open_source(SOURCE, config, stop=frames)]
    return session, predictions


@pytest.fixture(scope="module")
def offline_checkpoint(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("offline")
    config = tiny("train.epochs=1", "train.batch_size=2", "train.max_minutes=null")
    labels = toy_labelset(root / "labels", count=4, seed=0)
    return Path(train_offline(labels, config, root / "run")["checkpoint"])


def test_cached_features_equal_a_fresh_encoder_pass_of_their_version(tmp_path):
    config = tiny("online.lockstep=1", "online.lockstep_encoder=0.5")
    session, _ = _drive(config, tmp_path / "run")
    trainer = session.trainer
    assert trainer.encoder_steps > 0 and trainer.head_steps > 0
    current = trainer.info.encoder_steps
    checked = 0
    for record in session.replay.sample_derived(16, min_version=current):
        item = session.replay.get(record.frame_id)
        _, fresh = trainer.scoring_model.score_with_features(item.image)
        cached = torch.from_numpy(record.arrays[FEATURES].astype(np.float32))
        torch.testing.assert_close(cached, fresh[0], atol=2e-3, rtol=2e-3)  # float16
        assert record.arrays[CELLS].shape == tuple(fresh.shape[-2:])
        checked += 1
    assert checked > 0
    session.close()


def test_heads_mode_leaves_the_encoder_bit_identical(tmp_path, offline_checkpoint):
    # the toy frames give the branch's crops no labeled pixel, so what the heads learn
    # here is the branch's norm statistics (online.freeze_warm_branch_norms off)
    config = tiny("online.lockstep=2", "online.adapt=heads")
    session, _ = _drive(config, tmp_path / "run", init=offline_checkpoint)
    summary = session.close()
    assert summary["head_steps"] > 0 and summary["encoder_steps"] == 0
    before, _ = load_model(offline_checkpoint)
    after, _ = load_model(tmp_path / "run" / "online_checkpoint.pt")
    old = before.state_dict()
    changed = {n for n, p in after.state_dict().items() if not torch.equal(p, old[n])}
    assert changed and all(before.is_head(n) for n in changed)  # only the heads learned


def _branch_statistics(model) -> dict[str, torch.Tensor]:
    return {n: t.clone() for n, t in model.local.state_dict().items() if "running" in n}


def test_a_rehearsed_label_set_is_in_the_memory_before_the_stream_and_trained_on(tmp_path):
    from online_trav.online.rehearsal import SEQUENCE

    labels = toy_labelset(tmp_path / "labels", count=4, seed=0)
    config = tiny("online.lockstep=1", f"online.rehearse_labels={labels}")
    session = Session(config, tmp_path / "run")
    stored = [session.replay.get(i) for i in session.replay.ids()]
    assert len(stored) == 4 and {item.sequence for item in stored} == {SEQUENCE}
    assert stored[0].image.shape[0] == config.model.image_height  # at the working size
    assert session.trainer.ready  # before any frame of the stream
    frame = next(iter(open_source(SOURCE, config, stop=1)))
    session.push(frame)
    assert session.trainer.head_steps == 1  # the first frame already trains
    assert session.close()["rehearsed_frames"] == 4


@pytest.mark.parametrize("warm", [True, False])
def test_the_branch_keeps_its_norm_statistics_after_a_warm_start_and_learns_them_from_scratch(
    tmp_path, offline_checkpoint, warm
):
    # the stream's small batches would overwrite the statistics a warm start came with
    config = tiny("online.lockstep=0", "online.lockstep_encoder=0",
                  "online.freeze_warm_branch_norms=true")
    init = offline_checkpoint if warm else None
    session, _ = _drive(config, tmp_path / "run", init=init)
    trainer = session.trainer
    assert trainer.branch_norms_learn is not warm
    before = _branch_statistics(trainer.model)
    for _ in range(2):
        trainer.head_step()
        trainer.encoder_step()
    assert trainer.head_steps == 2 and trainer.encoder_steps == 2
    after = _branch_statistics(trainer.model)
    same = all(torch.equal(after[n], before[n]) for n in before)
    assert same is warm
    session.close()


def test_head_steps_fill_the_readout_bank_that_the_predictor_scores_with(tmp_path):
    # the tiny frames' cells are all unlabeled (labels cover no cell's majority), so the
    # contrast readout's unlabeled bank is the one that fills here
    config = tiny("online.lockstep=1", "model.readout=contrast", "model.local_weight=0")
    session, _ = _drive(config, tmp_path / "run")
    trainer = session.trainer
    assert trainer.head_steps > 0
    filled = trainer.model.bank.unlabeled
    assert filled.filled > 0
    averaged = trainer.scoring_model.bank.unlabeled
    assert torch.equal(averaged.vectors, filled.vectors)
    session.close()
    saved, _ = load_model(tmp_path / "run" / CHECKPOINT_NAME)
    assert saved.bank.unlabeled.filled == averaged.filled


def test_full_mode_takes_only_whole_network_steps(tmp_path):
    session, _ = _drive(tiny("online.lockstep=1", "online.adapt=full"), tmp_path / "run")
    summary = session.close()
    assert summary["encoder_steps"] > 0 and summary["head_steps"] == 0
    with ReplayMemory(tmp_path / "run" / "replay.db") as memory:
        assert memory.derived_count(min_version=0) == 0  # no features cached for nothing


def test_init_scores_frame_zero_as_the_offline_model_does(tmp_path, offline_checkpoint):
    config = tiny("online.lockstep=1")
    frame = next(iter(open_source(SOURCE, config, stop=1)))
    model, _ = load_model(offline_checkpoint)
    expected = model.score(frame.image)[0].numpy()
    for learn in (True, False):
        session = Session(config, tmp_path / f"run-{learn}", learn=learn, init=offline_checkpoint)
        prediction = session.push(frame)
        np.testing.assert_allclose(prediction.score, expected, atol=1e-5)
        summary = session.close()
        assert summary["init"] == str(offline_checkpoint)


def test_train_init_fine_tunes_from_the_checkpoint_weights(tmp_path, offline_checkpoint):
    config = tiny("train.epochs=1", "train.batch_size=2", "train.max_minutes=null")
    labels = toy_labelset(tmp_path / "labels", count=2, seed=1)
    summary = train_offline(labels, config, tmp_path / "tuned", init=offline_checkpoint)
    assert summary["init"] == str(offline_checkpoint) and summary["steps"] == 1
    with pytest.raises(ValueError, match="--init"):
        train_offline(labels, config, tmp_path / "tuned", resume=True, init=offline_checkpoint)


def test_the_online_checkpoint_keeps_only_what_resuming_needs(tmp_path, offline_checkpoint):
    config = tiny("online.lockstep=1", "online.lockstep_encoder=0.5")
    session, _ = _drive(config, tmp_path / "run", frames=14, init=offline_checkpoint)
    trainer = session.trainer
    weights = trainer.model.state_dict()
    heads = {k: v.clone() for k, v in weights.items() if trainer.model.is_head(k)}
    average = {k: v.clone() for k, v in trainer.average.model.state_dict().items()}
    summary = session.close()
    assert summary["encoder_steps"] > 0
    stored = torch.load(tmp_path / "run" / CHECKPOINT_NAME, weights_only=True)
    assert set(stored["model"]) == set(heads)  # no second copy of the encoder
    assert "encoder_optimizer" not in stored
    resumed = Session(config, tmp_path / "run", resume=True)
    model = resumed.trainer.model.state_dict()
    for name, value in model.items():  # heads: the trainer's own; encoder: the average's
        torch.testing.assert_close(value, heads.get(name, average[name]), rtol=0, atol=0)
    assert resumed.trainer.warm_start  # and with it the warm start's learning rates
    lrs = [g["lr"] for g in resumed.trainer.encoder_optimizer.param_groups]
    assert lrs == [config.online.lr * config.online.warm_start_lr_scale]
    resumed.trainer.encoder_step()
    resumed.close()


def test_lockstep_with_both_rates_is_reproducible(tmp_path):
    config = tiny("online.lockstep=1.5", "online.lockstep_encoder=0.25")
    runs = []
    for name in ("a", "b"):
        session, predictions = _drive(config, tmp_path / name, frames=16)
        runs.append((predictions[-1], session.close()))
    (a, sa), (b, sb) = runs
    np.testing.assert_array_equal(a.score, b.score)
    assert (sa["head_steps"], sa["encoder_steps"]) == (sb["head_steps"], sb["encoder_steps"])
    assert sa["encoder_steps"] > 0 and sa["head_steps"] > sa["encoder_steps"]
    assert a.snapshot.head_steps > 0  # the prediction says which path made its weights


def test_a_replay_memory_from_before_feature_caching_still_trains(tmp_path):
    config = tiny("online.lockstep=1", "online.lockstep_encoder=0.5")
    session, _ = _drive(config, tmp_path / "run", frames=14)
    session.close()
    db = tmp_path / "run" / "replay.db"
    with sqlite3.connect(db) as raw:  # what an older version of online-trav wrote
        raw.execute("DROP TABLE derived")
    session = Session(config, tmp_path / "run", resume=True)
    assert len(session.replay) > 0 and session.replay.derived_count(min_version=0) == 0
    session.trainer.encoder_step()  # re-encodes stale frames, so head steps have features
    assert session.replay.derived_count(min_version=0) > 0
    assert session.trainer.head_step() is not None
    session.close()


class RecordingSpy:
    """Stands in for a rerun recording: which entity was logged at which frame."""

    def __init__(self) -> None:
        self.logged: list[tuple[int, str]] = []
        self.frame = -1

    def set_time(self, timeline: str, **value) -> None:
        if timeline == "frame":
            self.frame = value["sequence"]

    def log(self, path: str, *args, **kwargs) -> None:
        self.logged.append((self.frame, path))

    def flush(self) -> None:
        pass

    def disconnect(self) -> None:
        pass


def test_recording_holds_ground_truth_the_closing_labels_and_both_step_counts(tmp_path):
    from online_trav.viz import open_viewer

    config = tiny("online.lockstep=1", "online.lockstep_encoder=0.5")
    viewer = open_viewer(f"save:{tmp_path / 'x.rrd'}", config.viz)
    viewer.rec = spy = RecordingSpy()
    session, _ = _drive(config, tmp_path / "run", frames=14, viewer=viewer)
    session.close()
    paths = {path for _, path in spy.logged}
    assert any(p.endswith("/ground_truth") for p in paths)
    assert {"metrics/model/head_steps", "metrics/model/encoder_steps"} <= paths
    assert "metrics/trainer/rejected" in paths  # the guard's rejections, beside the steps
    running = ("auroc", "within_row_auroc", "row_prior_auroc")
    assert {f"metrics/prequential/{name}" for name in running} <= paths
    labeled = {frame for frame, path in spy.logged if path.endswith("/label")}
    assert max(labeled) == 13  # the frames the closing flush labels are in the recording


def test_from_scratch_the_schedule_takes_encoder_steps_first(tmp_path, offline_checkpoint):
    # share 0: after the first encoder steps every step is a head step. The warm start's
    # checkpoint publishes its local branch alone (its own model settings), so it takes
    # head steps only
    config = tiny(
        "online.lockstep=0",
        "online.lockstep_encoder=0",
        "online.encoder_share=0",
        "online.encoder_first_steps=3",
        "model.local_weight=0",  # the cell heads alone: they wait for the encoder
    )
    for init, first in ((None, ["encoder"] * 3), (offline_checkpoint, [])):
        session, _ = _drive(config, tmp_path / f"run-{init is None}", init=init)
        kinds = []
        for _ in range(5):
            session.trainer.step()
            kinds.append(session.trainer.last_kind)
        assert kinds == first + ["head"] * (5 - len(first))
        session.close()


def test_with_the_branch_published_alone_head_steps_train_it_from_the_start(tmp_path):
    # local_share 1: the published score is the branch's, which needs no trained encoder;
    # every step is a head step of it alone, so the encoder and cell heads stay as they were
    config = tiny(
        "online.lockstep=0",
        "online.lockstep_encoder=0",
        "online.encoder_share=0.5",
        "online.encoder_first_steps=3",
    )
    session, _ = _drive(config, tmp_path / "run")
    trainer = session.trainer
    assert trainer.fast_parts == (False, True) and not trainer.reads_cells
    before = {n: t.clone() for n, t in trainer.model.state_dict().items()}
    kinds = []
    for _ in range(4):
        trainer.step()
        kinds.append(trainer.last_kind)
    assert kinds == ["head"] * 4 and trainer.encoder_steps == 0
    after = trainer.model.state_dict()
    changed = {n.split(".", 1)[0] for n, t in after.items() if not torch.equal(t, before[n])}
    assert changed == {"local"}
    assert set(trainer.losses) == {"local", "total"}
    session.close()
