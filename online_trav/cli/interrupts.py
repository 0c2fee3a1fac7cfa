"""How a stream ends on SIGINT or SIGTERM: between two frames, never inside one."""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from typing import Any


class FrameInterrupts:
    """SIGINT and SIGTERM end a stream between two frames: a signal that arrives while a
    frame is pushed (or the session starts) waits for that to finish; a second one does
    not wait. Raised inside a push, it left one SIGINT'd run with 103 frames counted and
    104 scored; raised while the session started, it skipped the session's close."""

    def __init__(self) -> None:
        self.holding = False
        self.pending: str | None = None

    def __call__(self, signum: int, frame: Any) -> None:
        name = signal.Signals(signum).name
        if self.holding and self.pending is None:
            self.pending = name
            return
        raise KeyboardInterrupt(name)

    @contextlib.contextmanager
    def held(self) -> Iterator[None]:
        """A signal in this block is kept for ``raise_pending``."""
        self.holding = True
        try:
            yield
        finally:
            self.holding = False

    def raise_pending(self) -> None:
        if self.pending is not None:
            raise KeyboardInterrupt(self.pending)

    @contextlib.contextmanager
    def installed(self) -> Iterator[FrameInterrupts]:
        """Handle both signals in this block; the earlier handlers come back after it."""
        earlier = {s: signal.signal(s, self) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for signum, handler in earlier.items():
                signal.signal(signum, handler)
