"""Lockstep flow control with a recorder (no ROS): step k waits for the recorder's progress.

Step k is held until the recorder has written step k - ``sim.recorder_lag`` on every plant
topic (its ``recorder_progress``), so no queue (SENSOR_QOS's depth) can wrap and the bag holds
every step whatever the load. A recorder that goes away is warned of, not waited for. The node
gives it its I/O: ``take_progress`` (the newest step recorded, or None), ``publisher_count``
(recorder_progress publishers matched) and ``wait`` (block until progress may have come).
"""
from __future__ import annotations

import threading
import time
from typing import Callable

#: a recorder whose progress stands still this long [s, wall] is taken for gone
#: (a SIGKILLed one is seen by DDS only when its lease ends, up to 20 s)
RECORDER_STALL_S = 3.0
#: without a recorder, look for one again after this many steps
RETRY_STEPS = 1000


class RecorderFlow:
    """``hold(k)`` before publishing step k; counts the steps held (``waits``)."""

    def __init__(self, lag: int, take_progress: Callable[[], int | None], publisher_count: Callable[[], int],
                 wait: Callable[[float], object], stop: threading.Event, logger,
                 clock: Callable[[], float] = time.monotonic, stall_s: float = RECORDER_STALL_S):
        self.lag, self.take_progress, self.publisher_count, self.wait = lag, take_progress, publisher_count, wait
        self.stop, self.logger, self.clock, self.stall_s = stop, logger, clock, stall_s
        self.recorded_k = -1  #: the newest step the recorder has written on all plant topics
        self.waits = 0  #: steps held until the recorder caught up
        self._no_recorder_until = 0  # no recorder seen: look again at this step
        self._stalled = False  # its progress stood still stall_s: not waited for until it moves

    def _take(self) -> None:
        k = self.take_progress()
        if k is not None:
            self.recorded_k = k

    def hold(self, k: int) -> None:
        """Return when step k may be published: costs a take every ``lag`` steps; without a
        recorder it looks again every RETRY_STEPS steps."""
        if k - self.recorded_k <= self.lag or k < self._no_recorder_until:
            return
        self._take()
        if self._stalled:  # taken for gone: not waited for again until it makes progress
            if self.recorded_k < 0:
                self._no_recorder_until = k + RETRY_STEPS
                return
            self._stalled = False
        held = False
        since, seen = self.clock(), self.recorded_k
        while k - self.recorded_k > self.lag and not self.stop.is_set():
            gone = self.publisher_count() == 0
            stalled = self.clock() - since > self.stall_s  # killed: DDS may take its lease (20 s) to see it
            if gone or stalled:
                self._give_up(k, gone, stalled)
                return
            held = True
            self.wait(0.1)
            self._take()
            if self.recorded_k != seen:
                since, seen = self.clock(), self.recorded_k
        self.waits += held

    def drain(self, last_k: int) -> None:
        """After the run's last step ``last_k``: return when the recorder has written it too (or is
        taken for gone), so that a run stopped now leaves a bag with every step."""
        self.hold(last_k + self.lag)

    def _give_up(self, k: int, gone: bool, stalled: bool) -> None:
        if self.recorded_k >= 0:
            why = "no recorder_progress publisher" if gone else \
                f"no progress for {self.stall_s:g} s; its bag will miss steps"
            self.logger.warning(f"the recorder went away at step {k} ({why}): stepping on without it")
        self.recorded_k = -1
        self._no_recorder_until = k + RETRY_STEPS
        self._stalled = stalled and not gone

    def wait_for_ready(self, timeout: float) -> bool:
        """Before step 0: wait for the recorder's first recorder_progress, which it sends once its
        readers have matched the publishers of every rig topic it records (step -1: nothing written
        yet); True when it came within ``timeout`` [s] (False: timed out or stopped)."""
        t_end = self.clock() + timeout
        while not self.stop.is_set():
            k = self.take_progress()
            if k is not None:
                self.recorded_k = k
                return True
            left = t_end - self.clock()
            if left <= 0:
                return False
            self.wait(min(left, 0.1))
        return False
