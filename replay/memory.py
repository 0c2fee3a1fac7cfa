"""SQLite-backed replay memory (WAL mode): bounded in frames and bytes, thread-safe.

Every insert is its own committed transaction, so a killed process loses nothing that was
committed; reopening the same file continues where it stopped, reservoir counts included.

The class holds the lock, the settings, the transactions and two short queries; the
rest of the SQL lives beside it:
``schema`` (the tables, opening a file, the ``meta`` counters), ``frame_rows`` and
``derived_rows`` (each table's rows and queries), ``capacity`` (the policies and eviction)
and ``sampling`` (the mixed draw).
"""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from replay import capacity, derived_rows, frame_rows, sampling
from replay.record import Derived, ReplayItem, decode_png, encode_png
from replay.schema import get_meta, open_database, set_meta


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
        capacity.check(policy, capacity_frames, capacity_bytes)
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
        self._db = open_database(self.path)

    # -- bookkeeping -------------------------------------------------------------------
    def __len__(self) -> int:
        with self._lock:
            return frame_rows.count(self._db)

    @property
    def nbytes(self) -> int:
        with self._lock:
            return int(frame_rows.count_and_bytes(self._db)[1])

    @property
    def seen(self) -> int:
        """Frames offered to the memory over its whole life (reservoir sampling needs it)."""
        with self._lock:
            return get_meta(self._db, "seen")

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
            return frame_rows.all_ids(self._db)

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
        with self._lock, self._transaction():
            stored = self._replace(item, mask)
            if stored is None and not replace_only:
                stored = self._add(item, mask)
        return stored

    @contextmanager
    def _transaction(self) -> Iterator[None]:
        """One write transaction: committed when the block ends, rolled back when it
        raises; an SQLite operational error (a full disk) is an OSError naming the file."""
        self._db.execute("BEGIN IMMEDIATE")
        try:
            yield
            self._db.execute("COMMIT")
        except sqlite3.OperationalError as exc:
            self._db.execute("ROLLBACK")
            raise OSError(f"replay memory {self.path}: {exc}") from None
        except BaseException:
            self._db.execute("ROLLBACK")
            raise

    def _add(self, item: ReplayItem, mask: bytes) -> int | None:
        """Inside an insert: count the frame as offered and store it as a new row (its id),
        unless the reservoir declines it (None); then evict down to the capacities."""
        image = encode_png(item.image, "image")
        nbytes = len(image) + len(mask)
        if nbytes > self.capacity_bytes:
            raise ValueError(f"frame {item.frame_index} ({nbytes} B) exceeds the replay capacity")
        seen = get_meta(self._db, "seen") + 1
        set_meta(self._db, "seen", seen)
        if capacity.reservoir_declines(self._db, self.policy, self.capacity_frames, seen, self.rng):
            return None
        new_id = frame_rows.insert(self._db, item, image, mask)
        if item.derived is not None:
            derived_rows.put(self._db, new_id, item.derived)
        self._evict(keep=new_id)
        return new_id

    def _replace(self, item: ReplayItem, mask: bytes) -> int | None:
        """Inside an insert: overwrite the frame's provisional row with ``item`` (its image
        stays); its id, or None when the frame has no provisional row."""
        frame_id = frame_rows.provisional_id(self._db, item.sequence, item.frame_index)
        if frame_id is None:
            return None
        derived = item.derived if item.derived is not None else self._rederived(frame_id, item.mask)
        frame_rows.update_label(self._db, frame_id, item, mask)
        if derived is not None:
            derived_rows.put(self._db, frame_id, derived)
        else:  # cells of the old label must not outlive it
            derived_rows.delete(self._db, frame_id)
        self._evict(keep=frame_id)  # the new label's PNG may be larger
        return frame_id

    def _rederived(self, frame_id: int, mask: np.ndarray) -> Derived | None:
        """The frame's stored derived arrays made anew for ``mask`` (None: none stored, or no
        ``rederive``)."""
        if self.rederive is None:
            return None
        stored = derived_rows.one(self._db, frame_id)
        return None if stored is None else self.rederive(stored, mask)

    def _evict(self, keep: int) -> None:
        """Remove frames until both capacities hold: oldest first (FIFO) or at random."""
        capacity.evict(
            self._db,
            policy=self.policy,
            capacity_frames=self.capacity_frames,
            capacity_bytes=self.capacity_bytes,
            rng=self.rng,
            keep=keep,
        )

    # -- derived arrays ----------------------------------------------------------------
    def put_derived(self, frame_id: int, derived: Derived) -> bool:
        """Store (or replace) a frame's derived arrays; False when the frame is gone. With
        ``rederive`` they are made for the frame's mask as stored now: a label that
        replaced the one they were computed from in the meantime wins."""
        with self._lock:
            mask = frame_rows.mask_blob(self._db, frame_id)
            if mask is None:
                return False
            if self.rederive is not None:
                derived = self.rederive(derived, decode_png(mask, color=False))
            derived_rows.put(self._db, frame_id, derived)
            return True

    def drop_derived(self, newer_than: int) -> int:
        """Forget derived arrays of a version above ``newer_than`` (made by a model that a
        resumed run no longer has); returns how many."""
        with self._lock:
            return derived_rows.drop_newer(self._db, newer_than)

    def derived_count(self, min_version: int) -> int:
        with self._lock:
            return derived_rows.count_at_least(self._db, min_version)

    def stale(self, min_version: int, limit: int) -> list[int]:
        """Up to ``limit`` frame ids whose derived arrays are missing or older than
        ``min_version``: missing first, then the oldest versions."""
        with self._lock:
            return derived_rows.stale(self._db, min_version, limit)

    def sample_derived(self, n: int, min_version: int) -> list[Derived]:
        """A batch of derived arrays of at least ``min_version``, mixed like ``sample``."""
        with self._lock:
            picks = self._draw(derived_rows.ids_at_least(self._db, min_version), n)
            rows = self.derived_of(sorted(set(picks)))  # under the same (re-entrant) lock
        return [rows[i] for i in picks]

    def _draw(self, ids: list[int], n: int) -> list[int]:
        """``recent_ratio`` of n ids from the newest ``recent_window``, the rest from all;
        never one of the ``held_back`` newest frames of the memory."""
        if self.held_back:
            held = set(self.newest(self.held_back))
            ids = [i for i in ids if i not in held]
        return sampling.mixed_draw(ids, n, self.rng, self.recent_ratio, self.recent_window)

    # -- reading -----------------------------------------------------------------------
    def newest(self, n: int) -> list[int]:
        """Ids of the ``n`` newest frames, oldest first."""
        with self._lock:
            return frame_rows.newest_ids(self._db, n)

    def derived_of(self, ids: list[int]) -> dict[int, Derived]:
        """The derived arrays of those frames that have them."""
        if not ids:
            return {}
        with self._lock:
            return derived_rows.of(self._db, ids)

    def items(self, ids: list[int]) -> dict[int, ReplayItem]:
        """The frames of those ids still stored."""
        if not ids:
            return {}
        with self._lock:
            return frame_rows.read(self._db, list(ids))

    def get(self, item_id: int) -> ReplayItem:
        with self._lock:
            found = frame_rows.read(self._db, [item_id])
        if item_id not in found:
            raise KeyError(f"replay memory {self.path} has no frame with id {item_id}")
        return found[item_id]

    def sample(self, n: int) -> list[ReplayItem]:
        """A mixed batch: ``recent_ratio`` of it from the newest frames, the rest from all.

        Ids are drawn and read under one lock, so a concurrent insert cannot evict a frame
        between the two.
        """
        with self._lock:
            picks = self._draw(frame_rows.all_ids(self._db), n)
            if not picks:
                return []
            rows = frame_rows.read(self._db, picks)
        return [rows[i] for i in picks]

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def __enter__(self) -> ReplayMemory:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
