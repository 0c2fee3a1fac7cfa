"""How every tool hands over its figures: JSON on stdout and, where asked, in a file."""

from __future__ import annotations

import json
from pathlib import Path


def emit(result: dict, out: Path | None, indent: int = 2) -> None:
    text = json.dumps(result, indent=indent)
    print(text)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
