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


REAP_SCRIPT = """
import os, sys
from multiprocessing import resource_tracker
sys.path.insert(0, {test_dir!r})
from test_design_worker import square_or_refuse
from tmd_control.runtime.design_worker import DesignWorker
a, b = DesignWorker(square_or_refuse), DesignWorker(square_or_refuse)
a.call(1.0), b.call(1.0)
tracker = resource_tracker._resource_tracker._pid
a.close()
kept = os.path.exists(f"/proc/{{tracker}}") and os.path.exists(f"/proc/{{b.pid}}")
pids = [a_pid for a_pid in (tracker, b.pid)]
b.close()
left = [p for p in pids if os.path.exists(f"/proc/{{p}}")]  # a zombie child still has its /proc entry
print(kept, left)
"""


def test_closing_the_last_worker_reaps_it_and_the_resource_tracker():
    # in a process of its own: this test process's other workers must not keep the tracker alive
    import subprocess
    import sys
    code = REAP_SCRIPT.format(test_dir=os.path.dirname(os.path.abspath(__file__)))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split("\n")[-2] == "True []", r.stdout  # tracker kept while b is open; nothing left after
