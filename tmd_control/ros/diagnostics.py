"""The shared ``/diagnostics`` builder: one status per node, values as strings, levels by name.

Each node states its health as (level, message, values); :func:`diagnostic_array` turns
that into the message, so every node reports the same way.
"""
from __future__ import annotations

from typing import Any, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR}


def _text(v: Any) -> str:
    """A value as diagnostics show it: floats with 6 significant digits."""
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def diagnostic_array(node, name: str, level: str, message: str, values: Mapping[str, Any]) -> DiagnosticArray:
    """A DiagnosticArray stamped with ``node``'s clock holding one status of hardware ``tmd_rig``,
    named '<node's fully qualified name>: <what>' (``name``'s part after ': ');
    the node's incompatible-QoS events (tmd_control.ros.qos.QosWatch) make it a warning at least."""
    watch = getattr(node, "_tmd_qos_watch", None)
    if watch is not None and watch.events:
        values = {**values, **watch.diagnostic_values()}
        message = f"{message}; incompatible QoS on {', '.join(sorted(watch.events))}"
        if level == "ok":
            level = "warn"
    # named by the node's fully qualified name (its namespace and any __node rename): two rigs'
    # entries on the one /diagnostics topic stay apart
    name = f"{node.get_fully_qualified_name()}: {name.split(': ', 1)[-1]}"
    st = DiagnosticStatus(name=name, hardware_id="tmd_rig", level=LEVELS[level], message=message,
                          values=[KeyValue(key=k, value=_text(v)) for k, v in values.items()])
    arr = DiagnosticArray(status=[st])
    arr.header.stamp = node.get_clock().now().to_msg()
    return arr


def controller_health(fatal: str | None, active: bool, counters) -> tuple[str, str]:
    """(level, message) of the control loop: error when it failed, warn when inactive or on bad input."""
    if fatal:
        return "error", fatal
    if not active:
        return "warn", "inactive: zero force"
    c = counters
    if c.stale or c.bad or c.missing or c.skew:
        return "warn", f"zero force on bad input: {c.last_problem}"
    return "ok", "running"
