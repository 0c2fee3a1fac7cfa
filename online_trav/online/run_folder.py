"""The run folder of a live run (``stream``, ``ros2``): what it holds, which folder a run
writes into, and the refusal to start a second run in one."""

from __future__ import annotations

import time
from pathlib import Path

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


def refuse_a_second_run(run_dir: Path | None, resuming: bool) -> None:
    """A new run must not mix its frames into the replay memory of another."""
    if not resuming and run_dir is not None and (run_dir / REPLAY_NAME).exists():
        raise ValueError(
            f"--out {run_dir} already holds a run ({REPLAY_NAME}): continue it with"
            f" --resume {run_dir}, or give a new folder"
        )
