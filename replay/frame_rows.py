"""Rows of the ``frames`` table: a ReplayItem encoded into its columns and decoded back,
and the queries on frames alone."""

from __future__ import annotations

import sqlite3

from replay.record import ReplayItem, decode_png, decode_pose, encode_pose

INSERT = (
    "INSERT INTO frames (time, pose, sequence, condition, frame_index, image,"
    " mask, nbytes, provisional) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)"
)
UPDATE_LABEL = (
    "UPDATE frames SET time = ?, pose = ?, condition = ?, mask = ?,"
    " nbytes = LENGTH(image) + ?, provisional = ? WHERE id = ?"
)
SELECT = (
    "SELECT id, time, pose, sequence, condition, frame_index, image, mask, provisional"
    " FROM frames WHERE id IN ({marks})"
)


def insert(db: sqlite3.Connection, item: ReplayItem, image: bytes, mask: bytes) -> int:
    """A new row for ``item`` with its encoded image and mask; its id."""
    values = (
        float(item.time),
        encode_pose(item.pose),
        item.sequence,
        item.condition,
        int(item.frame_index),
        image,
        mask,
        len(image) + len(mask),
        int(item.provisional),
    )
    return db.execute(INSERT, values).lastrowid


def update_label(db: sqlite3.Connection, frame_id: int, item: ReplayItem, mask: bytes) -> None:
    """Overwrite a row's label and metadata with ``item``'s; its image (and sequence and
    frame index) stay."""
    values = (
        float(item.time),
        encode_pose(item.pose),
        item.condition,
        mask,
        len(mask),
        int(item.provisional),
        frame_id,
    )
    db.execute(UPDATE_LABEL, values)


def provisional_id(db: sqlite3.Connection, sequence: str, frame_index: int) -> int | None:
    """The oldest row of that frame with a provisional label (None: there is none)."""
    row = db.execute(
        "SELECT id FROM frames WHERE sequence = ? AND frame_index = ? AND provisional = 1"
        " ORDER BY id",
        (sequence, int(frame_index)),
    ).fetchone()
    return None if row is None else row[0]


def read(db: sqlite3.Connection, ids: list[int]) -> dict[int, ReplayItem]:
    """The decoded rows of those ids still stored."""
    wanted = sorted(set(ids))
    rows = db.execute(SELECT.format(marks=",".join("?" * len(wanted))), wanted).fetchall()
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


def mask_blob(db: sqlite3.Connection, frame_id: int) -> bytes | None:
    """A row's encoded mask (None: no such row)."""
    row = db.execute("SELECT mask FROM frames WHERE id = ?", (frame_id,)).fetchone()
    return row[0] if row else None


def all_ids(db: sqlite3.Connection) -> list[int]:
    return [r[0] for r in db.execute("SELECT id FROM frames ORDER BY id")]


def newest_ids(db: sqlite3.Connection, n: int) -> list[int]:
    """Ids of the ``n`` newest rows, oldest first."""
    rows = db.execute("SELECT id FROM frames ORDER BY id DESC LIMIT ?", (n,))
    return [r[0] for r in rows][::-1]


def count(db: sqlite3.Connection) -> int:
    return db.execute("SELECT COUNT(*) FROM frames").fetchone()[0]


def count_and_bytes(db: sqlite3.Connection) -> tuple[int, int]:
    return db.execute("SELECT COUNT(*), COALESCE(SUM(nbytes), 0) FROM frames").fetchone()


def delete(db: sqlite3.Connection, frame_id: int) -> None:
    db.execute("DELETE FROM frames WHERE id = ?", (frame_id,))
