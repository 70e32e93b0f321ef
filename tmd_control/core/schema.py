"""The controller's and plant's parameter schema without ROS: names, defaults, meaning, ranges.

Names follow the core's YAML: ``plant.*``, ``design.*``, ``control.*``. The ROS shells
declare these (:mod:`tmd_control.ros.params`); offline code takes the same defaults with
:func:`defaults`, so a run is rebuilt from its parameters without importing ROS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from tmd_control.core.law import LAWS, law_params
from tmd_control.core.params import PAPER_PLANT


@dataclass(frozen=True)
class P:
    """One parameter: name, default, description, inclusive range, read-only at run time, live."""

    name: str
    default: Any
    description: str
    range: tuple[float, float] | None = None
    read_only: bool = False
    tunable: bool = True  #: a design/limit parameter (frozen when tuning.allow_runtime is false)
    safety: bool = False  #: a safety limit: read-only at run time unless safety.allow_runtime is true


PLANT = [
    P("plant.m1", PAPER_PLANT.m1, "main mass m1 [kg], > 0", (0.0, 1e9)),
    P("plant.m2", PAPER_PLANT.m2, "TMD mass m2 [kg], > 0", (0.0, 1e9)),
    P("plant.k1", PAPER_PLANT.k1, "floor-to-main-mass spring k1 [N/m], > 0", (0.0, 1e12)),
    P("plant.k2", PAPER_PLANT.k2, "main-mass-to-TMD spring k2 [N/m], > 0", (0.0, 1e12)),
    P("plant.c1", PAPER_PLANT.c1, "floor-to-main-mass damper c1 [N s/m], > 0", (0.0, 1e12)),
    P("plant.c2", PAPER_PLANT.c2, "main-mass-to-TMD damper c2 [N s/m], > 0", (0.0, 1e12)),
    P("plant.beta1", 0.0, "cubic term of spring 1 beta1 [N/m^3], >= 0 (Section 5)", (0.0, 1e15)),
    P("plant.beta2", 0.0, "cubic term of spring 2 beta2 [N/m^3], >= 0 (Section 5)", (0.0, 1e15)),
]

DESIGN = [
    P("design.r1", 1.0, "r1 = m1a/m1 > 0 (24): larger gives a larger skyhook damper c3a"),
    P("design.r2", 1e-3, "r2 = m2a/m2 > 0 (24): smaller gives a larger c3a and faster poles"),
    P("design.c1a", 50.0, "desired floor damper c1a [N s/m] (free parameter)"),
    P("design.c4a", math.nan, "TMD skyhook damper c4a [N s/m]; NaN = -c2 r1 (26) with use_recommended"),
    P("design.k1a", math.nan, "desired floor spring k1a [N/m] > 0; NaN = k1/r1 (29) with use_recommended"),
    P("design.beta1a", 0.0, "desired cubic term beta1a [N/m^3], > 0 with cubic springs (34)"),
    P("design.use_recommended", True, "set c4a = -c2 r1 (26) and k1a = k1/r1 (29)"),
]

CONTROL = [
    P("control.rate_hz", 1000.0, "control rate [Hz]; the design is validated at this rate", (1.0, 100000.0),
      read_only=True, tunable=False),
    P("control.delay_steps", 1, "samples of delay assumed by the sampled-data check", (0, 50),
      read_only=True, tunable=False),
    P("control.force_limit", 200.0, "actuator saturation |u| <= force_limit [N] (safety limit: read-only "
      "unless safety.allow_runtime)", (0.0, 1000.0), safety=True),
    P("control.law", "ida_pbc", "; ".join(f"{s.name}: {s.summary}" for s in LAWS.values())),
    *(P(f"control.{p.key}", p.default, p.description, (p.minimum, 1e12)) for p in law_params()),
    P("control.min_box", 0.0, "sampled loop must stay stable for ±min_box on m1..c2 at once "
      "(fraction, 0 = off)", (0.0, 0.99)),
    P("control.mode", "realtime", "realtime (own fixed-rate loop) | lockstep (one force per sensor pair)",
      read_only=True, tunable=False),
    P("control.sensor_timeout", 0.02, "realtime: a sample older than this [s] (now - stamp) gives zero force "
      "(safety limit: read-only unless safety.allow_runtime)", (0.001, 0.1), safety=True),
    P("control.max_stamp_skew", 0.0015, "displacement/velocity stamps must agree within this [s] (safety limit)",
      (0.0, 0.01), safety=True),
    P("control.max_future_stamp", 0.005, "realtime: a sample stamped further ahead of now [s] is bad input "
      "(safety limit)", (0.0, 0.05), safety=True),
    P("control.max_position", 1.0, "|x1|, |x2| beyond this [m] is an implausible reading (bad input); "
      "the rig's travel is well inside it (safety limit)", (0.001, 10.0), safety=True),
    P("control.max_velocity", 10.0, "|ẋ1|, |ẋ2| beyond this [m/s] is an implausible reading (bad input) "
      "(safety limit)", (0.001, 100.0), safety=True),
]

REALTIME = [
    P("realtime.tick", "c", "c: the realtime tick in C, never waiting for the GIL (tmd_control.ros.ctick; the "
      "Python tick where it is not built or the law needs Python) | python: the Python tick", read_only=True,
      tunable=False),
    P("realtime.priority", 0, "SCHED_FIFO priority of the loop thread, 0 = normal scheduler", (0, 99),
      read_only=True, tunable=False),
    P("realtime.cpu", -1, "pin the loop thread to this CPU, -1 = any", (-1, 1023), read_only=True,
      tunable=False),
    P("realtime.lock_memory", False, "mlockall the process", read_only=True, tunable=False),
    P("realtime.helper_nice", 0, "niceness of the process's executor, helper and middleware threads while "
      "the loop runs (negative: other load cannot hold them off while they hold the GIL or the loop's "
      "samples), 0 = leave them", (-20, 19), read_only=True, tunable=False),
]


EXCITATION = [  # law 'excitation' (identification run, tmd_control/core/excitation.py)
    P("excitation.type", "multisine", "multisine (random phases) | chirp (log sweep), period 1/f_min"),
    P("excitation.amplitude", 0.0, "peak force [N]; 0 = unset: law excitation is refused", (0.0, 1e9)),
    P("excitation.f_min", 0.05, "lowest line and line spacing [Hz]; the period is 1/f_min", (0.0, 1e6)),
    P("excitation.f_max", 2.0, "highest line [Hz]", (0.0, 1e6)),
    P("excitation.seed", 1, "seed of the multisine's random phases", (0, 2 ** 31 - 1)),
]


NODE = [
    P("autostart", True, "configure and activate at start", read_only=True),
    P("tuning.allow_runtime", True, "false freezes design and limit parameters at run time", read_only=True),
    P("tuning.min_interval", 0.1, "live tuning answers at most one change per this many seconds (a storm "
      "of requests then costs the loop's process a bounded share of the GIL); 0 = no limit",
      (0.0, 10.0), read_only=True),
    P("safety.allow_runtime", False, "true lets the safety limits (force limit, sensor timeout, stamp and "
      "range checks) change at run time, within their bounds", read_only=True),
]

CONTROLLER = PLANT + DESIGN + CONTROL + EXCITATION + REALTIME
"""Every parameter of tmd_controller except :data:`NODE` (declared first, see the node)."""


def defaults(schema: list[P]) -> dict[str, Any]:
    """{name: default} of ``schema``, flat as ROS parameters."""
    return {p.name: p.default for p in schema}
