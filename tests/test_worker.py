"""The bookkeeping thread: calls run in order, a failure reaches the caller once."""

import os
import sys
import threading
import time

import pytest

from online_trav.online.worker import OrderedWorker, prefetched


def test_calls_run_in_order_and_close_waits_for_them():
    seen: list[int] = []
    worker = OrderedWorker("test", max_queued=2)
    for i in range(50):
        worker.submit(seen.append, i)
    worker.close()
    assert seen == list(range(50))


def test_a_failure_is_raised_once_and_the_calls_after_it_are_dropped():
    seen: list[int] = []

    def fail() -> None:
        raise ValueError("bad scan")

    worker = OrderedWorker("test", max_queued=4)
    worker.submit(fail)
    worker.submit(seen.append, 1)
    with pytest.raises(RuntimeError, match="bad scan"):
        worker.close()
    worker.close()  # already reported: closes quietly
    assert seen == []


def test_prefetched_keeps_order_and_raises_the_readers_error_in_its_place():
    assert list(prefetched(range(20), depth=3)) == list(range(20))
    assert list(prefetched(range(5), depth=0)) == list(range(5))

    def broken():
        yield 1
        raise ValueError("corrupt PNG")

    got = []
    with pytest.raises(ValueError, match="corrupt PNG"):
        for item in prefetched(broken(), depth=2):
            got.append(item)
    assert got == [1]


def test_leaving_a_prefetched_loop_early_stops_the_reader():
    read = []

    def endless():
        i = 0
        while True:
            read.append(i)
            yield i
            i += 1

    for item in prefetched(endless(), depth=2):
        if item == 3:
            break
    time.sleep(0.5)  # a reader still running would go on appending
    count = len(read)
    time.sleep(0.3)
    assert len(read) == count <= 3 + 2 + 2


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="threads are reniced on Linux")
def test_the_helper_threads_run_as_much_nicer_as_asked():
    base = os.getpriority(os.PRIO_PROCESS, 0)

    def niceness() -> int:
        return os.getpriority(os.PRIO_PROCESS, threading.get_native_id())

    def read():
        yield niceness()

    assert list(prefetched(read(), depth=2, nice=4)) == [min(19, base + 4)]
    seen: list[int] = []
    worker = OrderedWorker("test", max_queued=2, nice=2)
    worker.submit(lambda: seen.append(niceness()))
    worker.close()
    assert seen == [min(19, base + 2)]
