"""The lockstep plant's stepping thread (no ROS): publish step k, wait for its force, advance.

Step k publishes /clock and the sensors stamped k·Ts (simulated time), waits for the force
stamped for step k (at most ``timeout`` seconds of wall clock, ``sim.peer_wait``: then
it counts a miss and the drive holds the last force until its watchdog), integrates one
period. With a recorder, step k is first held by the
:class:`~tmd_plant_sim.recorder_flow.RecorderFlow`. The node gives it its I/O.
"""
from __future__ import annotations

import json
import threading
import time
from typing import Callable

from tmd_control.runtime.rate_loop import PhaseTimes

THREAD_NAME = "tmd_plant_lockstep"
#: where a step's wall time goes: held for the recorder, publish, wait for the force, advance
PHASES = ("recorder", "publish", "wait", "advance")


class LockstepDriver:
    """Steps the Rig on a thread of its own until ``steps``, ``stop`` or a failure (``on_error``)."""

    def __init__(self, rig, publish_step: Callable[[int], None], take_forces: Callable[[], list[tuple[int, float]]],
                 wait: Callable[[float], object], advance: Callable[[float | None], None], *, period_ns: int,
                 steps: int | None, timeout: float, stop: threading.Event, logger,
                 on_error: Callable[[BaseException], None], flow=None, window: int = 120_000):
        """``take_forces``: every actuator_force waiting, in order, as (stamp [ns], u), refused ones left out;
        ``wait``: block until a force may have come; ``flow``: a RecorderFlow, or None."""
        self.rig, self.publish_step, self.take_forces, self.wait, self.advance = rig, publish_step, take_forces, \
            wait, advance
        self.period_ns, self.steps, self.timeout, self.stop, self.logger = period_ns, steps, timeout, stop, logger
        self.on_error, self.flow = on_error, flow
        self.finished = False
        self.missed = 0  #: steps whose force did not come within ``timeout``
        self.force, self.force_stamp = 0.0, -1  #: the newest force taken and its stamp
        self.recorder_wait_s = 0.0  #: wall time the steps were held for the recorder [s]
        self.phases = PhaseTimes(PHASES, window=window)  # [s]
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self.run, name=THREAD_NAME, daemon=True)
        self._thread.start()

    def join(self, timeout: float) -> bool:
        """Wait for the thread to end (after ``stop`` is set); True when it has."""
        if self._thread is not None:
            self._thread.join(timeout)
            return not self._thread.is_alive()
        return True

    def run(self) -> None:
        clock = time.perf_counter
        t_start = clock()
        try:
            while not self.stop.is_set():
                k = self.rig.k
                if self.steps is not None and k >= self.steps:
                    if self.flow is not None and k > 0:
                        self.flow.drain(k - 1)  # the run ends when its bag holds every step
                    self.finished = True
                    return
                stamp = k * self.period_ns
                t_rec = clock()
                if self.flow is not None:
                    self.flow.hold(k)
                if self.stop.is_set():
                    return
                t0 = clock()
                self.recorder_wait_s += t0 - t_rec
                self.publish_step(stamp)
                t1 = clock()
                got = self.wait_for_force(k, stamp)
                if self.stop.is_set():
                    return
                t2 = clock()
                self.advance(self.force if got else None)
                self.phases.add(t0 - t_rec, t1 - t0, t2 - t1, clock() - t2)
        except Exception as e:  # divergence or any other failure: reported, never a silent death
            self.on_error(e)
        finally:
            self.logger.info("lockstep summary: " + json.dumps(self.summary(clock() - t_start)))

    def summary(self, wall: float) -> dict:
        return {"steps": self.rig.k, "wall_s": round(wall, 3), "steps_per_s": round(self.rig.k / wall, 1),
                "recorder_waits": self.flow.waits if self.flow is not None else 0,
                "recorder_wait_s": round(self.recorder_wait_s, 3),
                **{k: round(v, 1) for k, v in self.phases.summary().items()}}

    def wait_for_force(self, k: int, stamp: int) -> bool:
        """Wait for the force stamped for step k (it becomes ``force``): True when it came, False
        after ``timeout`` (a miss: the drive holds the last one until its watchdog)."""
        deadline = time.monotonic() + self.timeout
        while not self.stop.is_set():
            for s, u in self.take_forces():  # every force, in order
                self.force, self.force_stamp = u, s
            if self.force_stamp == stamp:
                return True
            left = deadline - time.monotonic()
            if left <= 0:
                self.missed += 1
                self.logger.warning(f"no force for step {k} within {self.timeout:g} s: the drive "
                                    f"holds {self.force:g} N until its watchdog ({self.missed} missed)")
                return False
            self.wait(min(left, 0.1))
        return False
