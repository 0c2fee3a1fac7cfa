"""CPU priority of the stream's helpers: on 2 cores the predictor's frame must not queue
behind work that can wait (the trainer, odometry, labels, the reader)."""

from __future__ import annotations

import os
import sys
import threading


def lower_thread_priority(nice: int) -> None:
    """Make the calling thread ``nice`` steps nicer (Linux schedules threads one by one;
    elsewhere this would renice the whole process, so it is left alone). Threads it starts
    later inherit the value."""
    if nice and sys.platform.startswith("linux"):
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + nice))
