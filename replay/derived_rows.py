"""Rows of the ``derived`` table: a frame's derived arrays (one row a frame, with the
version of the process that made them) and the queries on them."""

from __future__ import annotations

import sqlite3

from replay.record import Derived, decode_arrays, encode_arrays


def put(db: sqlite3.Connection, frame_id: int, derived: Derived) -> None:
    """Store or replace the frame's derived arrays."""
    db.execute(
        "INSERT OR REPLACE INTO derived (frame_id, version, arrays) VALUES (?, ?, ?)",
        (frame_id, int(derived.version), encode_arrays(derived.arrays)),
    )


def delete(db: sqlite3.Connection, frame_id: int) -> None:
    db.execute("DELETE FROM derived WHERE frame_id = ?", (frame_id,))


def one(db: sqlite3.Connection, frame_id: int) -> Derived | None:
    """The frame's derived arrays (None: it has none)."""
    row = db.execute(
        "SELECT version, arrays FROM derived WHERE frame_id = ?", (frame_id,)
    ).fetchone()
    if row is None:
        return None
    return Derived(decode_arrays(row[1]), row[0], frame_id=frame_id)


def of(db: sqlite3.Connection, ids: list[int]) -> dict[int, Derived]:
    """The derived arrays of those frames that have them (``ids`` not empty)."""
    marks = ",".join("?" * len(ids))
    rows = db.execute(
        f"SELECT frame_id, version, arrays FROM derived WHERE frame_id IN ({marks})",
        list(ids),
    ).fetchall()
    return {r[0]: Derived(decode_arrays(r[2]), r[1], frame_id=r[0]) for r in rows}


def ids_at_least(db: sqlite3.Connection, min_version: int) -> list[int]:
    """Frame ids whose derived arrays are at least ``min_version``, oldest frame first."""
    rows = db.execute(
        "SELECT frame_id FROM derived WHERE version >= ? ORDER BY frame_id", (min_version,)
    )
    return [r[0] for r in rows]


def count_at_least(db: sqlite3.Connection, min_version: int) -> int:
    return db.execute(
        "SELECT COUNT(*) FROM derived WHERE version >= ?", (min_version,)
    ).fetchone()[0]


def drop_newer(db: sqlite3.Connection, newer_than: int) -> int:
    """Delete the derived arrays of a version above ``newer_than``; how many."""
    return db.execute("DELETE FROM derived WHERE version > ?", (newer_than,)).rowcount


def stale(db: sqlite3.Connection, min_version: int, limit: int) -> list[int]:
    """Up to ``limit`` frame ids whose derived arrays are missing or older than
    ``min_version``: missing first, then the oldest versions."""
    rows = db.execute(
        "SELECT f.id FROM frames f LEFT JOIN derived d ON d.frame_id = f.id"
        " WHERE d.version IS NULL OR d.version < ?"
        " ORDER BY COALESCE(d.version, -1), f.id LIMIT ?",
        (min_version, limit),
    ).fetchall()
    return [r[0] for r in rows]
