"""ROS parameter schema shared by the nodes: one place declares, one place reads back.

Names follow the core's YAML: ``plant.*``, ``design.*``, ``control.*``. ``collect``
turns the flat ROS parameters back into the nested dict that
:func:`tmd_control.params.config_from_dict` validates, so the node and ``tmd-design``
check the same thing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor


@dataclass(frozen=True)
class P:
    """One parameter: name, default, description, inclusive range, read-only at run time, live."""

    name: str
    default: Any
    description: str
    range: tuple[float, float] | None = None
    read_only: bool = False
    tunable: bool = True  #: a design/limit parameter (frozen when tuning.allow_runtime is false)


PLANT = [
    P("plant.m1", 10.0, "main mass m1 [kg], > 0", (0.0, 1e9)),
    P("plant.m2", 0.2, "TMD mass m2 [kg], > 0", (0.0, 1e9)),
    P("plant.k1", 10.0, "floor-to-main-mass spring k1 [N/m], > 0", (0.0, 1e12)),
    P("plant.k2", 3.0, "main-mass-to-TMD spring k2 [N/m], > 0", (0.0, 1e12)),
    P("plant.c1", 10.0, "floor-to-main-mass damper c1 [N s/m], > 0", (0.0, 1e12)),
    P("plant.c2", 2.0, "main-mass-to-TMD damper c2 [N s/m], > 0", (0.0, 1e12)),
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
    P("control.force_limit", 200.0, "actuator saturation |u| <= force_limit [N]", (0.0, 1e9)),
    P("control.law", "ida_pbc", "ida_pbc | passive | pd (relative PD baseline) | excitation (open loop, "
      "needs excitation.*)"),
    P("control.kp", 0.0, "relative PD stiffness [N/m] (law pd)", (0.0, 1e12)),
    P("control.kd", 0.0, "relative PD damping [N s/m] (law pd)", (0.0, 1e12)),
    P("control.mode", "realtime", "realtime (own fixed-rate loop) | lockstep (one force per sensor pair)",
      read_only=True, tunable=False),
    P("control.sensor_timeout", 0.02, "a sample older than this [s] gives zero force", (0.0, 10.0)),
    P("control.max_stamp_skew", 0.0015, "displacement/velocity stamps must agree within this [s]",
      (0.0, 10.0)),
]

EXCITATION = [  # law 'excitation' (identification run, tmd_control/core/excitation.py)
    P("excitation.type", "multisine", "multisine (random phases) | chirp (log sweep), period 1/f_min"),
    P("excitation.amplitude", 0.0, "peak force [N]; 0 = unset: law excitation is refused", (0.0, 1e9)),
    P("excitation.f_min", 0.05, "lowest line and line spacing [Hz]; the period is 1/f_min", (0.0, 1e6)),
    P("excitation.f_max", 2.0, "highest line [Hz]", (0.0, 1e6)),
    P("excitation.seed", 1, "seed of the multisine's random phases", (0, 2 ** 31 - 1)),
]

REALTIME = [
    P("realtime.priority", 0, "SCHED_FIFO priority of the loop thread, 0 = normal scheduler", (0, 99),
      read_only=True, tunable=False),
    P("realtime.cpu", -1, "pin the loop thread to this CPU, -1 = any", (-1, 1023), read_only=True,
      tunable=False),
    P("realtime.lock_memory", False, "mlockall the process", read_only=True, tunable=False),
]


def descriptor(p: P, read_only: bool) -> ParameterDescriptor:
    """A ParameterDescriptor with description, range and read-only flag."""
    d = ParameterDescriptor(description=p.description, read_only=read_only)
    if p.range is not None:
        if isinstance(p.default, bool):
            pass
        elif isinstance(p.default, int):
            d.integer_range = [IntegerRange(from_value=int(p.range[0]), to_value=int(p.range[1]), step=1)]
        elif isinstance(p.default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(p.range[0]),
                                                         to_value=float(p.range[1]), step=0.0)]
    return d


def declare(node, schema: list[P], frozen: bool = False) -> None:
    """Declare every parameter of ``schema``; tunable ones are read-only when ``frozen``.

    Raises ValueError with a clear message for a value of the wrong type or out of range.
    """
    for p in schema:
        try:
            node.declare_parameter(p.name, p.default, descriptor(p, p.read_only or (frozen and p.tunable)))
        except Exception as e:  # rclpy raises several types here; all mean a bad override
            raise ValueError(f"parameter {p.name}: {e} (expected a {type(p.default).__name__}"
                             f"{', e.g. 10.0 not 10' if isinstance(p.default, float) else ''})") from None


def nested(values: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """{'plant.m1': 10.0, ...} → {'plant': {'m1': 10.0}, ...}."""
    out: dict[str, dict[str, Any]] = {}
    for name, value in values.items():
        section, _, key = name.partition(".")
        out.setdefault(section, {})[key] = value
    return out


def collect(node, schema: list[P]) -> dict[str, Any]:
    """Current values of ``schema``'s parameters, flat by name."""
    return {p.name: node.get_parameter(p.name).value for p in schema}
