"""The bookkeeping thread: calls run in order, a failure reaches the caller once."""

import pytest

from online_trav.worker import OrderedWorker


def test_calls_run_in_order_and_drain_waits_for_them():
    seen: list[int] = []
    worker = OrderedWorker("test", max_queued=2)
    for i in range(50):
        worker.submit(seen.append, i)
    worker.drain()
    assert seen == list(range(50))
    worker.close()


def test_a_failure_is_raised_once_and_the_calls_after_it_are_dropped():
    seen: list[int] = []

    def fail() -> None:
        raise ValueError("bad scan")

    worker = OrderedWorker("test", max_queued=4)
    worker.submit(fail)
    worker.submit(seen.append, 1)
    with pytest.raises(RuntimeError, match="bad scan"):
        worker.drain()
    worker.submit(seen.append, 2)
    worker.close()  # already reported: closes quietly
    assert seen == []
