"""What the controller node does each tick, without ROS: check samples, run the law, limit.

The node converts messages to :class:`Sample` and calls :meth:`ControllerCore.tick`.
On stale, missing or bad input the force is zero (the passive TMD is the safe state);
a non-finite force is never returned. The active design is one immutable object,
swapped whole between ticks by :meth:`ControllerCore.swap`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from tmd_control.core.design import Design, make_design
from tmd_control.core.law import Law, make_law, saturate
from tmd_control.core.params import ParameterError, config_from_dict, nest, number
from tmd_control.core.schema import CONTROLLER, defaults

JOINTS = ("main_mass", "tmd")  #: joint names of relative_displacement / relative_velocity


@dataclass(frozen=True, slots=True)
class Sample:
    """One sensor message reduced to floats: (main_mass, tmd) values or why it is unusable."""

    stamp_ns: int  #: header stamp [ns]
    received: float  #: receive time [s, monotonic clock]
    a: float = math.nan  #: main_mass value (x1 or ẋ1)
    b: float = math.nan  #: tmd value (x2 or ẋ2)
    error: str | None = None  #: None when usable


def parse_joints(stamp_ns: int, received: float, names: Sequence[str], values: Sequence[float],
                 what: str) -> Sample:
    """Check a JointState's names and ``values`` (position or velocity) and reduce it to a Sample."""
    names = list(names)
    if len(values) != len(names):
        return Sample(stamp_ns, received, error=f"{what}: {len(values)} values for {len(names)} names")
    try:
        i, j = names.index(JOINTS[0]), names.index(JOINTS[1])
    except ValueError:
        return Sample(stamp_ns, received, error=f"{what}: joint names {names}, expected {list(JOINTS)}")
    a, b = float(values[i]), float(values[j])
    if not (math.isfinite(a) and math.isfinite(b)):
        return Sample(stamp_ns, received, error=f"{what}: non-finite value ({a}, {b})")
    return Sample(stamp_ns, received, a, b)


@dataclass(frozen=True)
class Active:
    """The design the loop runs, with its law and limits; replaced whole, never mutated."""

    design: Design
    law: Law
    force_limit: float
    sensor_timeout: float  #: [s] a sample older than this is stale
    max_stamp_skew: float  #: [s] displacement and velocity stamps must agree this closely

    @classmethod
    def build(cls, design: Design, sensor_timeout: float, max_stamp_skew: float) -> "Active":
        return cls(design, make_law(design.control, design.gains), design.control.force_limit,
                   sensor_timeout, max_stamp_skew)


def active_from_params(values: Mapping[str, Any]) -> Active:
    """The validated Active from the controller's flat ROS parameter values ('plant.m1': 10.0, ...).

    Missing names take the node's defaults (:data:`tmd_control.core.schema.CONTROLLER`), so
    offline code rebuilds a run without ROS. Raises ParameterError listing every failure,
    including a law the rig cannot run.
    """
    n = nest({**defaults(CONTROLLER), **values})
    control = n["control"]
    cfg = config_from_dict({"plant": n["plant"], "design": n["design"], "control": control,
                            "excitation": n.get("excitation", {})})
    design = make_design(cfg)
    if not design.valid:
        raise ParameterError("design refused: " + "; ".join(f"{c.name}: {c.detail}" for c in design.failures))
    return Active.build(design, number("control.sensor_timeout", control["sensor_timeout"], minimum=0.0),
                        number("control.max_stamp_skew", control["max_stamp_skew"], minimum=0.0))


@dataclass
class Counters:
    """Per-status tick counts, for diagnostics."""

    ok: int = 0
    saturated: int = 0
    stale: int = 0
    missing: int = 0
    bad: int = 0
    skew: int = 0
    last_problem: str = ""


class ControllerCore:
    """Latest samples in, force out.

    Displacement and velocity arrive as two messages; at a tick the newest of one may be
    a sample ahead of the other. The core keeps the last few good samples of each and
    uses the newest pair with equal stamps, so that race costs one sample of age, not a
    zero-force tick.
    """

    HISTORY = 8  #: good samples kept per topic for pairing

    def __init__(self, active: Active):
        self.active = active
        self.disp: Sample | None = None
        self.vel: Sample | None = None
        self._dh: dict[int, Sample] = {}
        self._vh: dict[int, Sample] = {}
        self.counters = Counters()

    def put_disp(self, s: Sample) -> None:
        """A new relative_displacement sample."""
        self.disp = s
        self._keep(self._dh, s)

    def put_vel(self, s: Sample) -> None:
        """A new relative_velocity sample."""
        self.vel = s
        self._keep(self._vh, s)

    def _keep(self, hist: dict[int, Sample], s: Sample) -> None:
        if s.error is None:
            hist[s.stamp_ns] = s
            if len(hist) > self.HISTORY:
                del hist[next(iter(hist))]  # dicts keep insertion order: drop the oldest

    def _pair(self) -> tuple[Sample, Sample] | None:
        """The newest displacement/velocity pair with equal stamps, if any."""
        common = self._dh.keys() & self._vh.keys()
        if not common:
            return None
        s = max(common)
        return self._dh[s], self._vh[s]

    def swap(self, active: Active) -> None:
        """Install a new validated design; the next tick uses it (one attribute store: atomic)."""
        self.active = active

    def tick(self, now: float) -> tuple[float, int | None, str]:
        """Force for the latest samples at monotonic time ``now``: (u, sensor stamp or None, status)."""
        act = self.active
        d, v = self.disp, self.vel
        c = self.counters
        if d is None or v is None:
            c.missing += 1
            return 0.0, None, "missing"
        for s in (d, v):
            if s.error:
                c.bad += 1
                c.last_problem = s.error
                return 0.0, s.stamp_ns, "bad"
        if d.stamp_ns != v.stamp_ns:
            pair = self._pair()
            if pair is not None:
                d, v = pair
        age = now - min(d.received, v.received)
        if age > act.sensor_timeout:
            c.stale += 1
            c.last_problem = f"newest sample is {age * 1e3:.1f} ms old (> {act.sensor_timeout * 1e3:g} ms)"
            return 0.0, d.stamp_ns, "stale"
        if abs(d.stamp_ns - v.stamp_ns) > act.max_stamp_skew * 1e9:
            c.skew += 1
            c.last_problem = (f"displacement and velocity stamps differ by "
                              f"{abs(d.stamp_ns - v.stamp_ns) / 1e6:.3f} ms")
            return 0.0, d.stamp_ns, "skew"
        u, sat = saturate(act.law(d.stamp_ns * 1e-9, d.a, d.b, v.a, v.b, math.nan), act.force_limit)
        if sat:
            c.saturated += 1
            return u, d.stamp_ns, "saturated"
        c.ok += 1
        return u, d.stamp_ns, "ok"
