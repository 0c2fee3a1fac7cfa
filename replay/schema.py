"""The replay file's SQL schema, opening it (WAL, migrations) and its ``meta`` counters."""

from __future__ import annotations

import sqlite3
from pathlib import Path

SCHEMA = """
CREATE TABLE IF NOT EXISTS frames (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    time REAL NOT NULL,
    pose BLOB,
    sequence TEXT NOT NULL,
    condition TEXT,
    frame_index INTEGER NOT NULL,
    image BLOB NOT NULL,
    mask BLOB NOT NULL,
    nbytes INTEGER NOT NULL,
    provisional INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS frames_by_index ON frames (sequence, frame_index);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS derived (
    frame_id INTEGER PRIMARY KEY,
    version INTEGER NOT NULL,
    arrays BLOB NOT NULL
);
"""
# ``derived`` is its own table, so that reading a frame's derived arrays never walks the
# overflow pages of its image blob; a memory written before the table existed gains it on
# opening, with every frame's derived arrays missing (online learning then recomputes them).
# ``provisional`` marks a label from a shorter future that the full label is to replace; a
# memory written before the column existed gains it on opening, every frame final.


def open_database(path: Path) -> sqlite3.Connection:
    """Connect in autocommit mode (transactions are explicit) with WAL journaling, create
    the tables a new file lacks and add the columns an older file lacks. Any SQLite error
    (a read-only or full disk, a file that is no database) is an OSError naming the file."""
    try:
        db = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
        db.execute("PRAGMA journal_mode=WAL")
        db.execute("PRAGMA synchronous=NORMAL")  # durable against process crashes
        db.executescript(SCHEMA)
        columns = {r[1] for r in db.execute("PRAGMA table_info(frames)")}
        if "provisional" not in columns:  # written before provisional labels
            db.execute("ALTER TABLE frames ADD COLUMN provisional INTEGER NOT NULL DEFAULT 0")
    except sqlite3.Error as exc:
        raise OSError(f"replay memory {path}: {exc}") from None
    return db


def get_meta(db: sqlite3.Connection, key: str) -> int:
    row = db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
    return int(row[0]) if row else 0


def set_meta(db: sqlite3.Connection, key: str, value: int) -> None:
    db.execute("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)", (key, value))
