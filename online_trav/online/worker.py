"""The stream's helper threads, so that its stages overlap on the cores: a reader that
decodes frames ahead of the predictor, and an ordered worker for the session's bookkeeping
(odometry, labels, replay inserts, viewer) after the score."""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

from online_trav.priority import lower_thread_priority

T = TypeVar("T")
POLL_S = 0.1  # how often a blocked reader looks whether the consumer has gone


class OrderedWorker:
    """Runs ``submit``-ted calls one after another on a daemon thread (``nice`` steps
    nicer than its caller).

    The queue is bounded, so a caller that outpaces the work is held back instead of
    piling up frames. The first exception stops the work; it is raised once in the
    caller, at the next ``submit`` or at ``close``."""

    def __init__(self, name: str, max_queued: int, nice: int = 0) -> None:
        self._queue: queue.Queue = queue.Queue(max_queued)
        self._error: BaseException | None = None
        self._reported = False
        self._nice = nice
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, call: Callable[..., None], *args) -> None:
        self.raise_if_failed()
        self._queue.put((call, args))

    def join(self) -> None:
        """Wait until every call submitted so far has run."""
        self._queue.join()

    def close(self) -> None:
        """Run what is queued, then stop the thread."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        self.raise_if_failed()

    def raise_if_failed(self) -> None:
        """Raise the first failure once; the calls after it are dropped. An OSError (a full
        disk) is raised as it is, to be one error line naming the file."""
        if self._error is not None and not self._reported:
            self._reported = True
            if isinstance(self._error, OSError):
                raise self._error
            message = f"background {self._thread.name} failed: {self._error}"
            raise RuntimeError(message) from self._error

    def _run(self) -> None:
        lower_thread_priority(self._nice)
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


class _Failure:
    def __init__(self, error: BaseException) -> None:
        self.error = error


_DONE = object()


def prefetched(items: Iterable[T], depth: int, nice: int = 0) -> Iterator[T]:
    """``items`` in order, read on a thread of their own (``nice`` steps nicer) up to
    ``depth`` ahead, so that reading and decoding the next frame overlaps the work on this
    one. An exception of the reader is raised here, where its item would have come; leaving
    the loop early stops the reader. ``depth`` 0 reads inline."""
    if depth <= 0:
        yield from items
        return
    ready: queue.Queue = queue.Queue(depth)
    gone = threading.Event()

    def put(item: object) -> bool:
        while not gone.is_set():
            try:
                ready.put(item, timeout=POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def read() -> None:
        lower_thread_priority(nice)
        try:
            for item in items:
                if not put(item):
                    return
            put(_DONE)
        except BaseException as exc:  # noqa: BLE001 - raised in the consumer
            put(_Failure(exc))

    threading.Thread(target=read, name="reader", daemon=True).start()
    try:
        while (item := ready.get()) is not _DONE:
            if isinstance(item, _Failure):
                raise item.error
            yield item
    finally:
        gone.set()
