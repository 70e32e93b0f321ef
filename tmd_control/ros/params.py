"""ROS side of the parameter schema: declare the parameters of :mod:`tmd_control.core.schema`,
read them back, and refuse an override (command line, params file) no parameter matches.

``collect`` gives the flat values that :func:`tmd_control.core.controller.active_from_params`
and :func:`tmd_plant_sim.rig.rig_from_params` validate, so the nodes and offline code check
the same thing.
"""
from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from tmd_control.core.schema import CONTROL, DESIGN, NODE, PLANT, REALTIME, P  # noqa: F401 (re-exported)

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


def declare(node, schema: list[P], frozen: bool = False, safety_frozen: bool = True) -> None:
    """Declare every parameter of ``schema``; tunable ones are read-only when ``frozen``, safety
    limits unless ``safety_frozen`` is False (the explicit opt-in).

    Raises ValueError with a clear message for a value of the wrong type or out of range.
    """
    for p in schema:
        try:
            node.declare_parameter(p.name, p.default, descriptor(
                p, p.read_only or (frozen and p.tunable) or (safety_frozen and p.safety)))
        except Exception as e:  # rclpy raises several types here; all mean a bad override
            raise ValueError(f"parameter {p.name}: {e} (expected a {type(p.default).__name__}"
                             f"{', e.g. 10.0 not 10' if isinstance(p.default, float) else ''})") from None


def collect(node, schema: list[P]) -> dict[str, Any]:
    """Current values of ``schema``'s parameters, flat by name."""
    return {p.name: node.get_parameter(p.name).value for p in schema}


def refuse_undeclared(node) -> None:
    """Raise ValueError when an override given to ``node`` (``-p name:=value`` or a params file)
    names no declared parameter: a misspelt name must not be silently ignored."""
    declared = set(node._parameters)
    unknown = sorted(n for n in node._parameter_overrides
                     if n not in declared and not n.startswith("qos_overrides."))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown} for node {node.get_name()} (misspelt?); "
                         f"known are {sorted(declared)}")
