"""Replay memory: capacities, insertion policies, mixed sampling, threads, reopen, SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from replay import ReplayItem, ReplayMemory


def _item(i: int, size=(8, 12)) -> ReplayItem:
    rng = np.random.default_rng(i)
    pose = np.eye(4)
    pose[0, 3] = i
    return ReplayItem(
        image=rng.integers(0, 255, (*size, 3), dtype=np.uint8),
        mask=(rng.random(size) > 0.5).astype(np.uint8),
        time=i / 10,
        pose=pose,
        sequence="seq",
        condition="snowy" if i % 2 else "night",
        frame_index=i,
    )


def test_round_trip_keeps_pixels_and_metadata(tmp_path):
    with ReplayMemory(tmp_path / "r.db") as memory:
        item = _item(3)
        item.mask[0, 0] = 255
        stored = memory.get(memory.insert(item))
    np.testing.assert_array_equal(stored.image, item.image)
    np.testing.assert_array_equal(stored.mask, item.mask)
    np.testing.assert_array_equal(stored.pose, item.pose)
    assert (stored.time, stored.condition, stored.frame_index) == (0.3, "snowy", 3)


def test_fifo_keeps_the_newest_within_frame_and_byte_capacity(tmp_path):
    memory = ReplayMemory(tmp_path / "r.db", capacity_frames=5)
    for i in range(12):
        memory.insert(_item(i))
    assert [memory.get(i).frame_index for i in memory.ids()] == [7, 8, 9, 10, 11]
    one = memory.nbytes / len(memory)
    small = ReplayMemory(tmp_path / "s.db", capacity_frames=100, capacity_bytes=int(3.5 * one))
    for i in range(10):
        small.insert(_item(i))
    assert len(small) == 3 and small.nbytes <= 3.5 * one


def test_reservoir_keeps_a_uniform_sample_of_the_stream(tmp_path):
    memory = ReplayMemory(tmp_path / "r.db", capacity_frames=50, policy="reservoir", seed=1)
    for i in range(500):
        memory.insert(_item(i, size=(2, 2)))
    kept = np.array([memory.get(i).frame_index for i in memory.ids()])
    assert len(kept) == 50 and memory.seen == 500
    assert 150 < kept.mean() < 350  # uniform over 0..499 (FIFO would give ~475)
    assert (kept < 250).sum() >= 15


def test_sampling_mixes_recent_frames_at_the_configured_ratio(tmp_path):
    memory = ReplayMemory(tmp_path / "r.db", recent_ratio=0.75, recent_window=10, seed=2)
    for i in range(100):
        memory.insert(_item(i, size=(2, 2)))
    batch = [item.frame_index for _ in range(50) for item in memory.sample(8)]
    recent_share = np.mean(np.array(batch) >= 90)
    assert 0.72 < recent_share < 0.85  # 0.75 from the window plus ~10% of the uniform part
    with pytest.raises(ValueError, match="recent_ratio"):
        ReplayMemory(tmp_path / "x.db", recent_ratio=1.5)


def test_reopen_continues_with_the_same_frames_and_counts(tmp_path):
    path = tmp_path / "r.db"
    with ReplayMemory(path, capacity_frames=20, policy="reservoir") as memory:
        for i in range(30):
            memory.insert(_item(i))
        ids, seen = memory.ids(), memory.seen
    with ReplayMemory(path, capacity_frames=20, policy="reservoir") as reopened:
        assert reopened.ids() == ids and reopened.seen == seen == 30


def test_concurrent_inserts_and_samples_are_safe(tmp_path):
    memory = ReplayMemory(tmp_path / "r.db", capacity_frames=15)
    errors: list[BaseException] = []

    def writer(offset: int) -> None:
        try:
            for i in range(40):
                memory.insert(_item(offset + i))
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    def reader() -> None:
        try:
            for _ in range(60):
                for item in memory.sample(4):
                    assert item.image.shape == (8, 12, 3)
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    memory.insert(_item(0))
    threads = [threading.Thread(target=writer, args=(k * 100,)) for k in range(2)]
    threads += [threading.Thread(target=reader) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(memory) == 15 and memory.seen == 81


WRITER = """
import sys, numpy as np
from replay import ReplayItem, ReplayMemory
memory = ReplayMemory(sys.argv[1], capacity_frames=10_000)
for i in range(10_000):
    memory.insert(ReplayItem(image=np.full((16, 16, 3), i % 255, np.uint8),
                             mask=np.ones((16, 16), np.uint8), frame_index=i))
    print(i, flush=True)
"""


def test_sigkill_loses_nothing_committed(tmp_path):
    path = tmp_path / "r.db"
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(path)],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    committed = -1
    deadline = time.monotonic() + 60
    while committed < 50 and time.monotonic() < deadline:
        committed = int(proc.stdout.readline())
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    with ReplayMemory(path) as memory:
        indices = [memory.get(i).frame_index for i in memory.ids()]
    assert len(indices) >= committed + 1  # every printed (committed) frame is there
    assert indices == list(range(len(indices)))


# --- provisional labels (issue 25, point 2) ---------------------------------------------


def _labeled(i: int, provisional: bool, features: bool = False) -> ReplayItem:
    from online_trav.online.features import feature_record

    item = _item(i, size=(16, 16))
    item.provisional = provisional
    if not provisional:  # the full horizon labels more of the frame
        item.mask = np.maximum(item.mask, np.eye(16, dtype=np.uint8))
    if features:
        rng = np.random.default_rng(100 + i)
        item.derived = feature_record(rng.standard_normal((4, 4, 4)), item.mask, 7)
    return item


def _derived(memory: ReplayMemory, frame_id: int):
    from replay.record import decode_arrays

    row = memory._db.execute(
        "SELECT version, arrays FROM derived WHERE frame_id = ?", (frame_id,)
    ).fetchone()
    return None if row is None else (row[0], decode_arrays(row[1]))


def test_a_final_label_replaces_the_provisional_one_and_keeps_its_features(tmp_path):
    import torch

    from online_trav.model.loss import cell_labels
    from online_trav.online.features import CELLS, FEATURES, relabel

    memory = ReplayMemory(tmp_path / "r.db", capacity_frames=4, rederive=relabel)
    ids = [memory.insert(_labeled(i, provisional=True, features=True)) for i in range(3)]
    before = _derived(memory, ids[0])
    assert memory.provisional_count() == 3 and memory.last_frame_index("seq", True) is None
    assert memory.insert(_labeled(0, provisional=False)) == ids[0]  # in place: same id
    assert memory.ids() == ids and memory.seen == 3 and len(memory) == 3
    stored = memory.get(ids[0])
    assert not stored.provisional and stored.frame_index == 0
    np.testing.assert_array_equal(stored.mask, _labeled(0, False).mask)
    version, arrays = _derived(memory, ids[0])
    assert version == before[0] == 7  # the features and their encoder version stay
    np.testing.assert_array_equal(arrays[FEATURES], before[1][FEATURES])
    cells = cell_labels(torch.from_numpy(stored.mask)[None], (4, 4))[0].numpy()
    np.testing.assert_array_equal(arrays[CELLS], cells)  # the cells are the new mask's
    assert not np.array_equal(arrays[CELLS], before[1][CELLS])
    # a refresh that read the provisional mask before the replacement stores the new cells
    memory.insert(_labeled(1, provisional=False))
    stale = relabel(_labeled(1, True, True).derived, _labeled(1, True).mask)
    memory.put_derived(ids[1], stale)
    cells = cell_labels(torch.from_numpy(memory.get(ids[1]).mask)[None], (4, 4))[0].numpy()
    np.testing.assert_array_equal(_derived(memory, ids[1])[1][CELLS], cells)
    # capacity counts frames, not labels: one more frame fits, the next evicts the oldest
    memory.insert(_labeled(3, provisional=True))
    memory.insert(_labeled(2, provisional=False))
    assert len(memory) == 4 and memory.seen == 4
    memory.insert(_labeled(4, provisional=True))
    assert [memory.get(i).frame_index for i in memory.ids()] == [1, 2, 3, 4]
    assert _derived(memory, ids[0]) is None  # went with its frame
    keys = [memory.get(i).frame_index for i in memory.ids()]
    assert len(keys) == len(set(keys)) and memory.last_frame_index("seq", True) == 2
    assert memory.last_frame_index("seq") == 4 and memory.provisional_count() == 2
    # a frame offered before but no longer stored (evicted, or declined) is not offered again
    assert memory.insert(_labeled(0, provisional=False), replace_only=True) is None
    assert memory.seen == 5 and len(memory) == 4
    # without rederive a replacement drops the features (their cells would be the old label's)
    plain = ReplayMemory(tmp_path / "p.db")
    first = plain.insert(_labeled(0, provisional=True, features=True))
    plain.insert(_labeled(0, provisional=False))
    assert _derived(plain, first) is None and len(plain) == 1


def test_a_replay_memory_from_before_provisional_labels_opens_with_every_frame_final(tmp_path):
    import sqlite3

    path = tmp_path / "old.db"
    with ReplayMemory(path) as memory:
        memory.insert(_item(5))
    db = sqlite3.connect(path)  # the frames table as it was before the column
    db.executescript(
        "CREATE TABLE f2 AS SELECT id, time, pose, sequence, condition, frame_index, image,"
        " mask, nbytes FROM frames; DROP TABLE frames; ALTER TABLE f2 RENAME TO frames;"
    )
    db.close()
    with ReplayMemory(path) as memory:
        assert not memory.get(memory.ids()[0]).provisional
        assert memory.last_frame_index("seq", final_only=True) == 5
        memory.insert(_labeled(6, provisional=True))
        assert memory.provisional_count() == 1 and len(memory) == 2
