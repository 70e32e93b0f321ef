"""The design worker: derivation in a child process, refusals come back as text, a dead worker restarts."""
import math
import os
import signal
import threading
import time

import pytest

from tmd_control.runtime.design_worker import DesignWorker, WorkerError

pytestmark = pytest.mark.timeout(60)


def square_or_refuse(x):
    """A derivation that refuses negative input and can be told to die or hang."""
    if x == "die":
        os._exit(3)
    if x == "hang":
        time.sleep(60)
    if x < 0:
        raise ValueError(f"x = {x}: must be >= 0")
    return math.sqrt(x), os.getpid()


def busy(seconds):
    """Pure-Python work: in this process it would hold the GIL."""
    end = time.perf_counter() + seconds
    n = 0
    while time.perf_counter() < end:
        n += 1
    return n


@pytest.fixture
def worker():
    w = DesignWorker(square_or_refuse, timeout=5.0)
    yield w
    w.close()


def test_result_comes_from_another_process(worker):
    value, pid = worker.call(16.0)
    assert value == 4.0 and pid != os.getpid() and pid == worker.pid


def test_refusal_is_a_value_error_with_the_message(worker):
    with pytest.raises(ValueError, match=r"x = -1: must be >= 0"):
        worker.call(-1)
    assert worker.call(4.0)[0] == 2.0  # still serving


def test_dead_or_hung_worker_is_an_error_and_restarts(worker):
    first = worker.pid
    with pytest.raises(WorkerError, match="died"):
        worker.call("die")
    assert worker.pid != first and worker.call(9.0)[0] == 3.0
    worker.timeout = 0.5
    with pytest.raises(WorkerError, match="did not answer within 0.5 s"):
        worker.call("hang")
    worker.timeout = 5.0
    assert worker.call(1.0)[0] == 1.0


def test_sigint_to_the_group_does_not_reach_the_worker_as_an_interrupt(worker):
    os.kill(worker.pid, signal.SIGINT)  # as Ctrl-C to the process group does
    time.sleep(0.2)
    assert worker.call(25.0)[0] == 5.0


def test_a_thread_of_the_caller_runs_while_the_worker_computes():
    w = DesignWorker(busy, timeout=10.0)
    try:
        w.call(0.0)  # started
        ticks = []
        stop = threading.Event()

        def loop():
            while not stop.is_set():
                ticks.append(time.perf_counter())
                time.sleep(0.001)
        th = threading.Thread(target=loop)
        th.start()
        n = w.call(0.5)  # half a second of pure Python in the worker
        stop.set()
        th.join()
        assert n > 0
        gaps = [b - a for a, b in zip(ticks, ticks[1:])]
        # the caller waited in recv (no GIL held): its thread kept ticking through the 0.5 s
        assert len(ticks) > 100 and max(gaps) < 0.2, (len(ticks), max(gaps))
    finally:
        w.close()
