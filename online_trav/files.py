"""Text and JSON files (calibration, presets, run folders, label sets, reports): read with
errors that name the file; text, JSON (and, through ``replaced``, any file) written
atomically, with errors that name the file too (a full disk's names none).

A truncated ``plan.json`` or ``summary.json`` used to end in ``Unterminated string``, a
binary calibration file in ``'utf-8' codec can't decode``, with no file named; and a
process killed while writing a JSON file left a truncated one behind.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any


def read_text(path: Path) -> str:
    """The text of ``path``; ValueError naming the file when it is not UTF-8 text."""
    try:
        return Path(path).read_text()
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a text file (byte {exc.start} is not UTF-8)") from None


def read_json(path: Path, kind: type = dict) -> Any:
    """The JSON value in ``path``, which must be a ``kind``; ValueError naming the file
    when it is not readable text, not JSON or of another kind."""
    try:
        value = json.loads(read_text(path))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc}); remove or restore it") from None
    if not isinstance(value, kind):
        raise ValueError(
            f"{path}: expected a JSON {_JSON_NAMES.get(kind, kind.__name__)}, found"
            f" {_JSON_NAMES.get(type(value), type(value).__name__)}"
        )
    return value


_JSON_NAMES = {dict: "object", list: "list", str: "string", int: "number", float: "number"}


@contextlib.contextmanager
def replaced(path: Path, tmp_suffix: str = ".tmp") -> Iterator[Path]:
    """Write ``path`` through a temporary file (the name yielded) and a rename: a kill at
    any moment leaves the old file or the new one, never a part; a failed write removes the
    temporary file. ``tmp_suffix`` for writers that insist on an extension (numpy's .npz)."""
    path = Path(path)
    tmp = path.with_name(path.name + tmp_suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:  # a full disk's write names no file: "[Errno 28] No space left"
        if exc.errno is not None and exc.filename in (None, str(tmp)):
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        raise
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: Path, text: str) -> None:
    """``text`` in ``path``, written atomically (``replaced``); an error names the file."""
    with replaced(path) as tmp:
        tmp.write_text(text)


def write_json(path: Path, value: Any, indent: int | None = 2, **dump: Any) -> None:
    """``value`` as JSON in ``path``, written atomically (``replaced``)."""
    write_text(path, json.dumps(value, indent=indent, **dump) + "\n")
