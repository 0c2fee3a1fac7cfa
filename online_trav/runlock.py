"""One process per run folder: ``RUN/run.lock`` holds its owner's PID under an exclusive
``flock``.

Two streams started together on one ``--out`` both found the folder free and mixed their
frames in one replay memory. The kernel drops a ``flock`` when its process dies, even by
SIGKILL, so a lock file that still names a PID but can be locked is stale: it is taken over
with a warning. A clean release empties the file; a folder that the lock itself created
and that holds nothing else is removed again, so a command that fails at start-up leaves
nothing behind.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
from collections.abc import Iterator
from pathlib import Path

LOCK_NAME = "run.lock"

log = logging.getLogger(__name__)


def _owner(fd: int) -> str:
    """The PID the lock file names ('' when empty)."""
    return os.pread(fd, 64, 0).decode(errors="replace").strip()


@contextlib.contextmanager
def run_lock(folder: Path | None) -> Iterator[None]:
    """Hold ``folder`` for this process (nothing to hold when it is None); a ValueError
    names the owner when another live process holds it."""
    if folder is None:
        yield
        return
    folder = Path(folder)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        owner = _owner(fd) or "unknown"
        os.close(fd)
        raise ValueError(
            f"{folder} is in use by process {owner} ({path}): wait for it to end or choose"
            " another folder"
        ) from None
    stale = _owner(fd)
    if stale:
        log.warning(
            "%s: process %s ended without releasing the folder (killed?); taking it over",
            path,
            stale,
        )
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    try:
        yield
    finally:
        os.ftruncate(fd, 0)
        if created and [p.name for p in folder.iterdir()] == [LOCK_NAME]:
            path.unlink()
            folder.rmdir()
        os.close(fd)  # closing drops the flock
