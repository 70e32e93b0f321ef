"""Reading a disturbance's dict: one number with its default and rule, the optional end window."""
from __future__ import annotations

import math
from typing import Any, Mapping

from tmd_control.core.params import ParameterError, number


def num(spec: Mapping[str, Any], key: str, default: float | None = None, *, positive=False,
         nonneg=False) -> float:
    """spec[key] (or ``default``) checked by the core's one numeric rule (:func:`number`)."""
    where = f"disturbance '{spec.get('type')}'"
    if key not in spec:
        if default is None:
            raise ParameterError(f"{where}: missing '{key}'; add {key}: <number>")
        return default
    return number(f"{where}: {key}", spec[key], minimum=0.0 if positive or nonneg else None,
                  strict=positive)



def window(spec: Mapping[str, Any]) -> tuple[float, float]:
    """Optional end of a continuous profile: (duration after t0, fade_out), with a clear error."""
    if "duration" not in spec:
        return math.inf, 0.0
    dur = num(spec, "duration", positive=True)
    fade = num(spec, "fade_out", min(1.0, dur / 4), nonneg=True)
    if fade > dur:
        raise ParameterError(f"disturbance '{spec.get('type')}': fade_out = {fade} exceeds duration = {dur}")
    return dur, fade
