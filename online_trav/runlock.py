"""One process per run folder: ``RUN/run.lock`` holds its owner's PID under an exclusive
``flock`` for as long as the owner writes there.

Two streams started together on one ``--out`` both found the folder free and mixed their
frames in one replay memory. The kernel drops a ``flock`` when its process dies, even by
SIGKILL, so a lock file that still names a PID but can be locked is stale: it is taken over
with a warning. A command checks the folder (``check``) under the lock before it writes
anything: a refused folder is left exactly as it was, without a lock file, and a folder
that the lock itself created is removed again. A release removes the lock file, so a
finished run leaves only its own files.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
from collections.abc import Callable, Iterator
from pathlib import Path

LOCK_NAME = "run.lock"

log = logging.getLogger(__name__)


def _owner(fd: int) -> str:
    """The PID the lock file names ('' when empty)."""
    return os.pread(fd, 64, 0).decode(errors="replace").strip()


def _locked(path: Path) -> tuple[int, bool]:
    """An open descriptor of ``path`` under this process's flock, and whether this call
    created the file; a ValueError names the owner when another live process holds it.

    A releasing owner removes the file, so a descriptor locked after that names a file
    that is gone (or another one by now): such a lock is dropped and taken again."""
    while True:
        try:
            fd, created = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644), True
        except FileExistsError:
            fd, created = os.open(path, os.O_RDWR | os.O_CREAT, 0o644), False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = _owner(fd) or "unknown"
            os.close(fd)
            raise ValueError(
                f"{path.parent} is in use by process {owner} ({path}): wait for it to end or"
                " choose another folder"
            ) from None
        try:
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                return fd, created
        except FileNotFoundError:
            pass
        os.close(fd)


def _undo(folder: Path, path: Path, fd: int, created_file: bool, created_folder: bool) -> None:
    """Remove the lock file (when ``created_file``) and a folder made for the lock alone."""
    if created_file:
        path.unlink(missing_ok=True)
    if created_folder and not any(folder.iterdir()):
        folder.rmdir()
    os.close(fd)  # closing drops the flock


@contextlib.contextmanager
def run_lock(folder: Path | None, check: Callable[[], None] | None = None) -> Iterator[None]:
    """Hold ``folder`` for this process (nothing to hold when it is None). ``check`` runs
    under the lock before anything is written: what it raises leaves the folder as it was.
    A ValueError names the owner when another live process holds the folder."""
    if folder is None:
        if check is not None:
            check()
        yield
        return
    folder = Path(folder)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    try:
        fd, created_file = _locked(path)
    except BaseException:
        if created and not any(folder.iterdir()):
            folder.rmdir()
        raise
    try:
        if check is not None:
            check()
    except BaseException:
        _undo(folder, path, fd, created_file, created)
        raise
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
        _undo(folder, path, fd, True, created)
