"""The insertion policies and capacities: whether the reservoir takes a frame, and which
frames go when the memory is over its frame or byte capacity."""

from __future__ import annotations

import sqlite3

import numpy as np

from replay import derived_rows, frame_rows

POLICIES = ("fifo", "reservoir")


def check(policy: str, capacity_frames: int, capacity_bytes: int) -> None:
    """A ValueError for a policy or capacities a memory cannot have."""
    if policy not in POLICIES:
        raise ValueError(f"replay policy {policy!r}: expected one of {', '.join(POLICIES)}")
    if capacity_frames < 1 or capacity_bytes < 1:
        raise ValueError("replay capacities must be positive")


def reservoir_declines(
    db: sqlite3.Connection, policy: str, capacity_frames: int, seen: int, rng: np.random.Generator
) -> bool:
    """Whether a full reservoir turns away the ``seen``-th frame offered (FIFO never does):
    it keeps each with probability capacity / seen, so the memory stays a uniform sample."""
    if policy != "reservoir":
        return False
    return frame_rows.count(db) >= capacity_frames and rng.random() >= capacity_frames / seen


def evict(
    db: sqlite3.Connection,
    *,
    policy: str,
    capacity_frames: int,
    capacity_bytes: int,
    rng: np.random.Generator,
    keep: int,
) -> None:
    """Remove frames (and their derived arrays) until both capacities hold: oldest first
    (FIFO) or at random (reservoir); never ``keep``."""
    while True:
        count, total = frame_rows.count_and_bytes(db)
        if count <= capacity_frames and total <= capacity_bytes:
            return
        victim = _victim(db, policy, rng, keep)
        if victim is None:
            return
        frame_rows.delete(db, victim)
        derived_rows.delete(db, victim)


def _victim(db: sqlite3.Connection, policy: str, rng: np.random.Generator, keep: int) -> int | None:
    """The frame to remove next: the oldest but ``keep`` (FIFO) or any but it (reservoir)."""
    if policy == "fifo":
        row = db.execute(
            "SELECT id FROM frames WHERE id != ? ORDER BY id LIMIT 1", (keep,)
        ).fetchone()
        return None if row is None else row[0]
    ids = [r[0] for r in db.execute("SELECT id FROM frames WHERE id != ?", (keep,))]
    return ids[int(rng.integers(len(ids)))] if ids else None
