"""One background thread that runs submitted calls in order: the session's bookkeeping
(odometry, labels, replay inserts, viewer) off the path from frame to score."""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable


class OrderedWorker:
    """Runs ``submit``-ted calls one after another on a daemon thread.

    The queue is bounded, so a caller that outpaces the work is held back instead of
    piling up frames. The first exception stops the work; it is raised once in the
    caller, at the next ``submit``, ``drain`` or ``close``."""

    def __init__(self, name: str, max_queued: int) -> None:
        self._queue: queue.Queue = queue.Queue(max_queued)
        self._error: BaseException | None = None
        self._reported = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, call: Callable[..., None], *args) -> None:
        self.raise_if_failed()
        self._queue.put((call, args))

    def drain(self) -> None:
        """Wait until every submitted call has run."""
        self._queue.join()
        self.raise_if_failed()

    def close(self) -> None:
        """Run what is queued, then stop the thread."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        self.raise_if_failed()

    def raise_if_failed(self) -> None:
        """Raise the first failure once; the calls after it are dropped."""
        if self._error is not None and not self._reported:
            self._reported = True
            raise RuntimeError(f"background bookkeeping failed: {self._error}") from self._error

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            try:
                if item is None:
                    return
                if self._error is None:  # after a failure the rest is dropped
                    call, args = item
                    call(*args)
            except BaseException as exc:  # noqa: BLE001 - handed to the caller
                self._error = exc
            finally:
                self._queue.task_done()
