"""The controller's realtime tick (ROS layer): newest sensors in, one force out, its phase times.

One object with one entry, ``tick(k, deadline)``, called by the fixed-rate loop
(tmd_control.runtime.rate_loop.FixedRateLoop); everything it counts is here (``phases``) or
in the core (``core.counters``), so another implementation of the tick can replace it whole.
"""
from __future__ import annotations

import time
from typing import Callable

from tmd_control.core.controller import MAX_MESSAGE_BYTES, ControllerCore, Sample, parse_joints
from tmd_control.recording import cdr
from tmd_control.runtime.rate_loop import PhaseTimes
from tmd_control.ros.force_output import ForceOutput, encode_force
from tmd_control.ros.throttle import Throttle

#: where a realtime tick's time goes: take (both drains), decode (CDR → samples), law
#: (the core's tick), encode (the force's CDR), publish; p50/p99 in /diagnostics
PHASES = ("take", "decode", "law", "encode", "publish")


def sample_from_cdr(raw: bytes, received_ns: int, field: str, reader: cdr.JointStateReader | None = None) -> Sample:
    """A JointState's bytes → Sample of its ``field`` ('position' or 'velocity'); ``reader``
    keeps the layout of the topic's previous message (one precompiled struct when it repeats).

    A message longer than a two-joint JointState can be is refused unread, so a huge one
    costs the loop a length check, not a decode.
    """
    topic = "relative_displacement" if field == "position" else "relative_velocity"
    if len(raw) > MAX_MESSAGE_BYTES:
        return Sample(0, received_ns, error=f"{topic}: {len(raw)}-byte message refused unread "
                                            f"(a 2-joint JointState is under {MAX_MESSAGE_BYTES} bytes)")
    try:
        m = reader.read(raw) if reader is not None else cdr.decode_joint_state(raw)
    except cdr.CdrError as e:
        return Sample(0, received_ns, error=f"{topic}: undecodable message ({e})")
    return parse_joints(m.stamp_ns, received_ns, m.name, getattr(m, field), f"{topic}.{field}")


class ZeroForceWarning:
    """'zero force: <status> input (<why>)', at most once a second (the loops call it per tick)."""

    def __init__(self, logger, core: ControllerCore, clock: Callable[[], float] = time.monotonic):
        self.logger, self.core = logger, core
        self.throttle = Throttle(1.0, clock)

    def __call__(self, status: str) -> None:
        if status not in ("ok", "saturated") and self.throttle.ready() is not None:
            self.logger.warning(f"zero force: {status} input ({self.core.counters.last_problem})")


class RealtimeTick:
    """Take the newest displacement and velocity, run the core's tick, publish the force."""

    def __init__(self, core: ControllerCore, disp, vel, output: ForceOutput, warn: ZeroForceWarning):
        self.core, self.disp, self.vel, self.output, self.warn = core, disp, vel, output, warn
        self.phases = PhaseTimes(PHASES)
        self._read_disp, self._read_vel = cdr.JointStateReader(), cdr.JointStateReader()

    def tick(self, k: int, deadline: float) -> None:
        core = self.core
        if self.output.closed:
            return
        clock = time.perf_counter
        t0 = clock()
        got_d, got_v = self.disp.drain_with_time(), self.vel.drain_with_time()
        t1 = clock()
        now = time.time_ns()  # after the takes, on the clock the plant stamps with: age = now - stamp
        if got_d is not None:
            core.put_disp(sample_from_cdr(got_d[0], got_d[1], "position", self._read_disp), now)
        if got_v is not None:
            core.put_vel(sample_from_cdr(got_v[0], got_v[1], "velocity", self._read_vel), now)
        t2 = clock()
        u, stamp, status = core.tick(now)
        t3 = clock()
        data = encode_force(u, stamp if stamp is not None else time.time_ns())
        t4 = clock()
        self.output.send(data)
        t5 = clock()
        self.phases.add(t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)
        self.warn(status)
