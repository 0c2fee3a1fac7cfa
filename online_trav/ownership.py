"""Which command's folder a folder is, and whether a command may write into it: one rule
for every command that writes a folder (``stream``, ``ros2``, ``label``, ``train``,
``eval``, ``compare``, ``report``).

Each command makes one kind of folder. It takes a new or empty folder; a folder of its own
kind only as it says (``--resume``, ``--overwrite``, or replacing its summary); and refuses
any other, with one line saying what is there and how to go on. The check runs under the
run lock before anything is written (``owned``), so a refused folder is left as it was.
A stream into a label set had replaced its summary.json and mixed a replay memory into it
(the check looked for ``replay.db`` only), and an ``eval --out`` onto a run folder had
replaced the run's summary.
"""

from __future__ import annotations

import contextlib
import enum
from collections.abc import Iterator
from dataclasses import dataclass, field
from fnmatch import fnmatchcase
from pathlib import Path

from online_trav.runlock import LOCK_NAME, run_lock

SUMMARY_NAME = "summary.json"
SHOWN = 4
"""Names an error line lists of what a folder holds."""
NEUTRAL = (LOCK_NAME, "*.rrd")
"""Names of no kind: the lock, and recordings, which ``--viz save:`` puts anywhere."""
TEMPORARY = ("*.tmp", "*.tmp.npz")
"""What an atomic write killed midway leaves (files.replaced)."""


@dataclass(frozen=True)
class Kind:
    """A kind of folder: the command that makes it, the names only it writes (``marks``,
    glob patterns) and the others it writes too (``shared``)."""

    name: str
    maker: str
    marks: tuple[str, ...]
    shared: tuple[str, ...] = (SUMMARY_NAME, *TEMPORARY)

    def marked_by(self, name: str) -> bool:
        return any(fnmatchcase(name, p) for p in self.marks)

    def writes(self, name: str) -> bool:
        return self.marked_by(name) or any(fnmatchcase(name, p) for p in self.shared)


# the names of the modules that write them (online/run_folder.py, labelset.py, ...), here
# without importing those; tests/test_ownership.py keeps them equal
LIVE_RUN = Kind(
    "stream run", "stream or ros2",
    ("replay.db", "replay.db-*", "online_checkpoint.pt", "model.json", "prequential.png",
     "prequential.npz"),
)
LABEL_SET = Kind("label set", "label", ("images", "labels", "gt", "poses.txt"))
TRAINING_RUN = Kind("training run", "train", ("checkpoint.pt", "train_summary.json"))
REPORT = Kind(
    "report", "report",
    ("plan.json", "cells", "models", "report.json", "report.md", "grid_*.png"),
    ("labels", *TEMPORARY),
)
COMPARISON = Kind("comparison", "compare", ("compare.png",))
EVALUATION = Kind("evaluation", "eval", ())
"""Only a summary.json: what ``eval --out`` writes."""
KINDS = (LIVE_RUN, LABEL_SET, TRAINING_RUN, REPORT, COMPARISON, EVALUATION)


class Use(enum.Enum):
    """How a command takes a folder of its own kind."""

    NEW = "new"  # refused: a second run would mix into the first
    REPLACE = "replace"  # its files are replaced (label --overwrite, eval, compare)
    CONTINUE = "continue"  # it goes on there (--resume, a report's cells)


@dataclass(frozen=True)
class Survey:
    """What a folder holds: its names (lock and recordings aside), the kinds they are of
    (none: empty, or the user's own files; several: mixed) and the names its kind does
    not write."""

    names: list[str]
    kinds: tuple[Kind, ...] = ()
    extra: list[str] = field(default_factory=list)

    @property
    def kind(self) -> Kind | None:
        return self.kinds[0] if len(self.kinds) == 1 else None

    def what(self) -> str:
        """'a label set (images, labels, ...)' and the like, for an error line."""
        shown = ", ".join(self.names[:SHOWN]) + (", ..." if len(self.names) > SHOWN else "")
        if not self.kinds:
            return f"files that online-trav did not write ({shown})"
        if len(self.kinds) > 1:
            return f"a {' and a '.join(k.name for k in self.kinds)} mixed ({shown})"
        return f"{_article(self.kinds[0].name)} (of `{self.kinds[0].maker}`: {shown})"


def _article(name: str) -> str:
    return f"{'an' if name[0] in 'aeiou' else 'a'} {name}"


def survey(folder: Path) -> Survey:
    """What ``folder`` holds and whose it is (an absent folder holds nothing)."""
    if not folder.is_dir():
        return Survey([])
    names = sorted(
        p.name for p in folder.iterdir() if not any(fnmatchcase(p.name, n) for n in NEUTRAL)
    )
    kinds = _kinds(names) if names else []
    if len(kinds) != 1:
        return Survey(names, tuple(kinds))
    return Survey(names, (kinds[0],), [n for n in names if not kinds[0].writes(n)])


def _kinds(names: list[str]) -> list[Kind]:
    """The kinds whose marks are among ``names``, but for those whose marks here another
    of them writes too (a report's labels/ is no label set); a lone summary.json is an
    evaluation's."""
    marked = [k for k in KINDS if any(k.marked_by(n) for n in names)]

    def absorbed(kind: Kind) -> bool:
        others = [o for o in marked if o is not kind]
        return all(any(o.writes(n) for o in others) for n in names if kind.marked_by(n))

    kinds = [k for k in marked if not absorbed(k)]
    if not kinds and all(EVALUATION.writes(n) for n in names):
        return [EVALUATION]
    return kinds


def claim(
    folder: Path, makes: Kind, use: Use, option: str, command: str, again: str = ""
) -> None:
    """Whether ``command`` may write its ``makes`` into ``folder`` (given as ``option``);
    a ValueError says what is there and how to go on. ``again`` is the way on from a
    folder of its own kind that ``Use.NEW`` refuses (``continue it with --resume``)."""
    found = survey(folder)
    where = f"{option} {folder}"
    if not found.names:
        return
    if found.kind is makes:
        if use is Use.NEW:
            way = again or "give a new folder"
            raise ValueError(f"{where} already holds {found.what()}: {way}")
        if use is Use.CONTINUE or not found.extra:
            return
        raise ValueError(
            f"{where} holds more than {_article(makes.name)} ({', '.join(found.extra[:SHOWN])}):"
            f" give {command} a folder of its own"
        )
    raise ValueError(f"{where} holds {found.what()}: {_way(makes, use, option, command)}")


def _way(makes: Kind, use: Use, option: str, command: str) -> str:
    """How to go on from a folder of another kind."""
    if use is not Use.CONTINUE:
        return f"give {command} a new or empty folder"
    if option == "--resume":
        return f"--resume takes the folder of {_article(makes.name)}"
    return f"give {command} {_article(makes.name)} to go on with, or a new or empty folder"


@contextlib.contextmanager
def owned(
    folder: Path | None, makes: Kind, use: Use, option: str, command: str, again: str = ""
) -> Iterator[None]:
    """Hold ``folder`` (the run lock) for as long as ``command`` writes there, once
    ``claim`` accepts it; nothing to hold when it is None."""
    if folder is None:
        yield
        return
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{option} {folder} is a file, not a folder: give a folder")
    with run_lock(folder, lambda: claim(folder, makes, use, option, command, again)):
        yield
