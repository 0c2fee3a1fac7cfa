"""The run folder of a live run (``stream``, ``ros2``): what it holds, which folder a run
writes into, and how a run holds it (the ownership rule of ``online_trav.ownership``)."""

from __future__ import annotations

import contextlib
import time
from pathlib import Path

from online_trav.ownership import LIVE_RUN, Use, owned

REPLAY_NAME = "replay.db"
CHECKPOINT_NAME = "online_checkpoint.pt"
PLOT_NAME = "prequential.png"
MODEL_NAME = "model.json"  # the run's model section: its frames and features are of it
SUMMARY_NAME = "summary.json"


def live_run_folder(out: Path | None, resume: Path | None, learn: bool, kind: str) -> Path | None:
    """``--resume``'s folder, else ``--out``, else (when learning) a new
    ``runs/KIND-DATE-TIME``; a frozen run without either keeps no folder."""
    if resume is not None and out is not None and resume != out:
        raise ValueError("--resume RUN writes into RUN; leave out --out or give the same folder")
    if resume is not None and not resume.is_dir():
        raise FileNotFoundError(f"--resume {resume}: run folder does not exist")
    run_dir = resume or out
    if run_dir is None and learn:
        run_dir = Path("runs") / time.strftime(f"{kind}-%Y%m%d-%H%M%S")
    return run_dir


def owned_run(
    run_dir: Path | None, resuming: bool, command: str
) -> contextlib.AbstractContextManager[None]:
    """The run folder held for ``command`` (``stream``, ``ros2``): a new run takes a new or
    empty folder, since it must not mix its frames into the replay memory of another;
    ``--resume`` takes a stream run's folder."""
    if resuming:
        return owned(run_dir, LIVE_RUN, Use.CONTINUE, "--resume", command)
    again = f"continue it with --resume {run_dir}, or give a new folder"
    return owned(run_dir, LIVE_RUN, Use.NEW, "--out", command, again)
