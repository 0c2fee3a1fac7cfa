"""SQLite-backed replay memory (WAL mode): bounded in frames and bytes, thread-safe.

Every insert is its own committed transaction, so a killed process loses nothing that was
committed; reopening the same file continues where it stopped, reservoir counts included.
"""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from replay.record import (
    Derived,
    ReplayItem,
    decode_arrays,
    decode_png,
    decode_pose,
    encode_arrays,
    encode_png,
    encode_pose,
)

POLICIES = ("fifo", "reservoir")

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


class ReplayMemory:
    """Bounded store of labeled frames with FIFO or reservoir insertion.

    ``sample(n)`` draws ``recent_ratio`` of the batch from the ``recent_window`` newest frames
    and the rest uniformly from the whole memory, so new conditions are learned quickly
    while old ones are rehearsed. ``sample_derived(n, min_version)`` draws the same way among
    the frames whose derived arrays are at least that version.
    """

    def __init__(
        self,
        path: str | Path,
        capacity_frames: int = 1000,
        capacity_bytes: int = 1 << 30,
        policy: str = "fifo",
        recent_ratio: float = 0.5,
        recent_window: int = 50,
        seed: int = 0,
        rederive: Callable[[Derived, np.ndarray], Derived] | None = None,
    ) -> None:
        if policy not in POLICIES:
            raise ValueError(f"replay policy {policy!r}: expected one of {', '.join(POLICIES)}")
        if capacity_frames < 1 or capacity_bytes < 1:
            raise ValueError("replay capacities must be positive")
        if not 0.0 <= recent_ratio <= 1.0:
            raise ValueError(f"replay recent_ratio {recent_ratio} must lie in [0, 1]")
        self.path = Path(path)
        self.capacity_frames = capacity_frames
        self.capacity_bytes = capacity_bytes
        self.policy = policy
        self.recent_ratio = recent_ratio
        self.recent_window = max(1, recent_window)
        self.rng = np.random.default_rng(seed)
        # derived arrays made anew for a frame's current mask (they hold cells computed from
        # the label): a relabelled frame keeps its features; None: they are dropped
        self.rederive = rederive
        self.held_back = 0  # the newest frames no draw takes (the publishing guard's slice)
        self._lock = threading.RLock()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")  # durable against process crashes
            self._db.executescript(SCHEMA)
            columns = {r[1] for r in self._db.execute("PRAGMA table_info(frames)")}
            if "provisional" not in columns:  # written before provisional labels
                self._db.execute(
                    "ALTER TABLE frames ADD COLUMN provisional INTEGER NOT NULL DEFAULT 0"
                )
        except sqlite3.Error as exc:  # a read-only or full disk, a file that is no database
            raise OSError(f"replay memory {self.path}: {exc}") from None

    # -- bookkeeping -------------------------------------------------------------------
    def _meta(self, key: str) -> int:
        row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return int(row[0]) if row else 0

    def _set_meta(self, key: str, value: int) -> None:
        self._db.execute("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)", (key, value))

    def __len__(self) -> int:
        with self._lock:
            return self._db.execute("SELECT COUNT(*) FROM frames").fetchone()[0]

    @property
    def nbytes(self) -> int:
        with self._lock:
            return int(
                self._db.execute("SELECT COALESCE(SUM(nbytes), 0) FROM frames").fetchone()[0]
            )

    @property
    def seen(self) -> int:
        """Frames offered to the memory over its whole life (reservoir sampling needs it)."""
        with self._lock:
            return self._meta("seen")

    def last_frame_index(self, sequence: str, final_only: bool = False) -> int | None:
        """The highest frame index stored for a sequence (None: none of its frames);
        ``final_only``: among the frames with a final label (where a resumed stream goes on,
        so that the frames after it, provisional ones included, get their final labels)."""
        final = " AND provisional = 0" if final_only else ""
        with self._lock:
            row = self._db.execute(
                f"SELECT MAX(frame_index) FROM frames WHERE sequence = ?{final}", (sequence,)
            ).fetchone()
        return row[0]

    def provisional_count(self) -> int:
        """Frames whose stored label is provisional."""
        with self._lock:
            return self._db.execute(
                "SELECT COUNT(*) FROM frames WHERE provisional = 1"
            ).fetchone()[0]

    def ids(self) -> list[int]:
        with self._lock:
            return [r[0] for r in self._db.execute("SELECT id FROM frames ORDER BY id")]

    # -- insertion ---------------------------------------------------------------------
    def insert(self, item: ReplayItem, replace_only: bool = False) -> int | None:
        """Store a frame; returns its id, or None when the reservoir declined it.

        A frame (sequence and frame index) stored with a provisional label is not a new
        frame: the item replaces that row in place (same id, so the same place in FIFO
        order and in the recent window; ``seen`` unchanged), and keeps the row's derived
        arrays, made anew for the new mask by ``rederive``, unless the item brings its own.
        ``replace_only``: the frame was offered before (its provisional label), so when no
        provisional row is left (declined or evicted since) nothing is stored (None). A
        replacement keeps the stored image (the same frame's): only the label is encoded."""
        mask = encode_png(item.mask, "mask")
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                replaced = self._replace(item, mask)
                if replaced is not None or replace_only:
                    self._db.execute("COMMIT")
                    return replaced
                image = encode_png(item.image, "image")
                nbytes = len(image) + len(mask)
                if nbytes > self.capacity_bytes:
                    raise ValueError(
                        f"frame {item.frame_index} ({nbytes} B) exceeds the replay capacity"
                    )
                seen = self._meta("seen") + 1
                self._set_meta("seen", seen)
                count = self._db.execute("SELECT COUNT(*) FROM frames").fetchone()[0]
                if (
                    self.policy == "reservoir"
                    and count >= self.capacity_frames
                    and self.rng.random() >= self.capacity_frames / seen
                ):
                    self._db.execute("COMMIT")
                    return None
                row = self._db.execute(
                    "INSERT INTO frames (time, pose, sequence, condition, frame_index, image,"
                    " mask, nbytes, provisional) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        float(item.time),
                        encode_pose(item.pose),
                        item.sequence,
                        item.condition,
                        int(item.frame_index),
                        image,
                        mask,
                        nbytes,
                        int(item.provisional),
                    ),
                )
                new_id = row.lastrowid
                if item.derived is not None:
                    self._put_derived(new_id, item.derived)
                self._evict(keep=new_id)
                self._db.execute("COMMIT")
            except sqlite3.OperationalError as exc:  # a full disk: said naming the file
                self._db.execute("ROLLBACK")
                raise OSError(f"replay memory {self.path}: {exc}") from None
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
        return new_id

    def _replace(self, item: ReplayItem, mask: bytes) -> int | None:
        """Inside an insert: overwrite the frame's provisional row with ``item`` (its image
        stays); its id, or None when the frame has no provisional row."""
        rows = self._db.execute(
            "SELECT id FROM frames WHERE sequence = ? AND frame_index = ? AND provisional = 1"
            " ORDER BY id",
            (item.sequence, int(item.frame_index)),
        ).fetchall()
        if not rows:
            return None
        frame_id = rows[0][0]
        derived = item.derived if item.derived is not None else self._rederived(frame_id, item.mask)
        self._db.execute(
            "UPDATE frames SET time = ?, pose = ?, condition = ?, mask = ?,"
            " nbytes = LENGTH(image) + ?, provisional = ? WHERE id = ?",
            (
                float(item.time),
                encode_pose(item.pose),
                item.condition,
                mask,
                len(mask),
                int(item.provisional),
                frame_id,
            ),
        )
        if derived is not None:
            self._put_derived(frame_id, derived)
        else:  # cells of the old label must not outlive it
            self._db.execute("DELETE FROM derived WHERE frame_id = ?", (frame_id,))
        self._evict(keep=frame_id)  # the new label's PNG may be larger
        return frame_id

    def _rederived(self, frame_id: int, mask: np.ndarray) -> Derived | None:
        """The frame's stored derived arrays made anew for ``mask`` (None: none stored, or no
        ``rederive``)."""
        if self.rederive is None:
            return None
        row = self._db.execute(
            "SELECT version, arrays FROM derived WHERE frame_id = ?", (frame_id,)
        ).fetchone()
        if row is None:
            return None
        return self.rederive(Derived(decode_arrays(row[1]), row[0], frame_id=frame_id), mask)

    def _evict(self, keep: int) -> None:
        """Remove frames until both capacities hold: oldest first (FIFO) or at random."""
        while True:
            count, total = self._db.execute(
                "SELECT COUNT(*), COALESCE(SUM(nbytes), 0) FROM frames"
            ).fetchone()
            if count <= self.capacity_frames and total <= self.capacity_bytes:
                return
            if self.policy == "fifo":
                victim = self._db.execute(
                    "SELECT id FROM frames WHERE id != ? ORDER BY id LIMIT 1", (keep,)
                ).fetchone()
            else:
                ids = [
                    r[0] for r in self._db.execute("SELECT id FROM frames WHERE id != ?", (keep,))
                ]
                victim = (ids[int(self.rng.integers(len(ids)))],) if ids else None
            if victim is None:
                return
            self._db.execute("DELETE FROM frames WHERE id = ?", victim)
            self._db.execute("DELETE FROM derived WHERE frame_id = ?", victim)

    # -- derived arrays ----------------------------------------------------------------
    def _put_derived(self, frame_id: int, derived: Derived) -> None:
        self._db.execute(
            "INSERT OR REPLACE INTO derived (frame_id, version, arrays) VALUES (?, ?, ?)",
            (frame_id, int(derived.version), encode_arrays(derived.arrays)),
        )

    def put_derived(self, frame_id: int, derived: Derived) -> bool:
        """Store (or replace) a frame's derived arrays; False when the frame is gone. With
        ``rederive`` they are made for the frame's mask as stored now: a label that
        replaced the one they were computed from in the meantime wins."""
        with self._lock:
            row = self._db.execute("SELECT mask FROM frames WHERE id = ?", (frame_id,)).fetchone()
            if not row:
                return False
            if self.rederive is not None:
                derived = self.rederive(derived, decode_png(row[0], color=False))
            self._put_derived(frame_id, derived)
            return True

    def drop_derived(self, newer_than: int) -> int:
        """Forget derived arrays of a version above ``newer_than`` (made by a model that a
        resumed run no longer has); returns how many."""
        with self._lock:
            return self._db.execute(
                "DELETE FROM derived WHERE version > ?", (newer_than,)
            ).rowcount

    def derived_count(self, min_version: int) -> int:
        with self._lock:
            return self._db.execute(
                "SELECT COUNT(*) FROM derived WHERE version >= ?", (min_version,)
            ).fetchone()[0]

    def stale(self, min_version: int, limit: int) -> list[int]:
        """Up to ``limit`` frame ids whose derived arrays are missing or older than
        ``min_version``: missing first, then the oldest versions."""
        with self._lock:
            rows = self._db.execute(
                "SELECT f.id FROM frames f LEFT JOIN derived d ON d.frame_id = f.id"
                " WHERE d.version IS NULL OR d.version < ?"
                " ORDER BY COALESCE(d.version, -1), f.id LIMIT ?",
                (min_version, limit),
            ).fetchall()
        return [r[0] for r in rows]

    def sample_derived(self, n: int, min_version: int) -> list[Derived]:
        """A batch of derived arrays of at least ``min_version``, mixed like ``sample``."""
        with self._lock:
            ids = [
                r[0]
                for r in self._db.execute(
                    "SELECT frame_id FROM derived WHERE version >= ? ORDER BY frame_id",
                    (min_version,),
                )
            ]
            picks = self._draw(ids, n)
            rows = self.derived_of(sorted(set(picks)))  # under the same (re-entrant) lock
        return [rows[i] for i in picks]

    def _draw(self, ids: list[int], n: int) -> list[int]:
        """``recent_ratio`` of n ids from the newest ``recent_window``, the rest from all;
        never one of the ``held_back`` newest frames of the memory."""
        if self.held_back:
            held = set(self.newest(self.held_back))
            ids = [i for i in ids if i not in held]
        if not ids or n < 1:
            return []
        n_recent = int(round(n * self.recent_ratio))
        picks = [int(i) for i in self.rng.choice(ids[-self.recent_window :], size=n_recent)]
        picks += [int(i) for i in self.rng.choice(ids, size=n - n_recent)]
        return picks

    # -- reading -----------------------------------------------------------------------
    def _rows(self, ids: list[int]) -> dict[int, ReplayItem]:
        marks = ",".join("?" * len(set(ids)))
        rows = self._db.execute(
            "SELECT id, time, pose, sequence, condition, frame_index, image, mask, provisional"
            f" FROM frames WHERE id IN ({marks})",
            sorted(set(ids)),
        ).fetchall()
        return {
            r[0]: ReplayItem(
                id=r[0],
                time=r[1],
                pose=decode_pose(r[2]),
                sequence=r[3],
                condition=r[4],
                frame_index=r[5],
                image=decode_png(r[6], color=True),
                mask=decode_png(r[7], color=False),
                provisional=bool(r[8]),
            )
            for r in rows
        }

    def newest(self, n: int) -> list[int]:
        """Ids of the ``n`` newest frames, oldest first."""
        with self._lock:
            rows = self._db.execute("SELECT id FROM frames ORDER BY id DESC LIMIT ?", (n,))
            return [r[0] for r in rows][::-1]

    def derived_of(self, ids: list[int]) -> dict[int, Derived]:
        """The derived arrays of those frames that have them."""
        if not ids:
            return {}
        marks = ",".join("?" * len(ids))
        with self._lock:
            rows = self._db.execute(
                f"SELECT frame_id, version, arrays FROM derived WHERE frame_id IN ({marks})",
                list(ids),
            ).fetchall()
        return {r[0]: Derived(decode_arrays(r[2]), r[1], frame_id=r[0]) for r in rows}

    def items(self, ids: list[int]) -> dict[int, ReplayItem]:
        """The frames of those ids still stored."""
        if not ids:
            return {}
        with self._lock:
            return self._rows(list(ids))

    def get(self, item_id: int) -> ReplayItem:
        with self._lock:
            found = self._rows([item_id])
        if item_id not in found:
            raise KeyError(f"replay memory {self.path} has no frame with id {item_id}")
        return found[item_id]

    def sample(self, n: int) -> list[ReplayItem]:
        """A mixed batch: ``recent_ratio`` of it from the newest frames, the rest from all.

        Ids are drawn and read under one lock, so a concurrent insert cannot evict a frame
        between the two.
        """
        with self._lock:
            ids = [r[0] for r in self._db.execute("SELECT id FROM frames ORDER BY id")]
            picks = self._draw(ids, n)
            if not picks:
                return []
            rows = self._rows(picks)
        return [rows[i] for i in picks]

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def __enter__(self) -> ReplayMemory:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
