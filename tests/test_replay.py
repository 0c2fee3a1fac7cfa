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
