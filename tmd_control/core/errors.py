"""The one validation rule of every parameter, and its error (no imports from the project).

A leaf of the core: params, law, excitation, schema and the simulator's loaders all use it,
so none of them imports another to check a number.
"""
from __future__ import annotations

import math
from typing import Any, Mapping


class ParameterError(ValueError):
    """A parameter is missing, of the wrong type, non-finite, out of range or not one of its choices."""


def number(name: str, value: Any, *, minimum: float | None = None, strict: bool = False,
           integer: bool = False, hint: str = "") -> Any:
    """``value`` as a finite float (an int with ``integer``), >= ``minimum`` (> with ``strict``).

    Raises ParameterError naming ``name``, the value, the rule and what to do.
    """
    kind = "a whole number" if integer else "a number"
    ok_type = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok_type:
        key = name.rpartition(".")[2]
        raise ParameterError(
            f"{name} = {value!r} ({type(value).__name__}): expected {kind}; "
            f"write it as a plain number in the YAML file, e.g. {key}: {1 if integer else 1.0}")
    if not math.isfinite(value):
        raise ParameterError(f"{name} = {value}: must be finite; give a real number")
    if minimum is not None and (value <= minimum if strict else value < minimum):
        raise ParameterError(f"{name} = {value:g}: must be {'>' if strict else '>='} {minimum:g}"
                             f"{'; ' + hint if hint else ''}")
    return int(value) if integer else float(value)


def positive(name: str, value: Any) -> float:
    """``value`` > 0 as a float (see :func:`number`)."""
    return number(name, value, minimum=0.0, strict=True, hint="give a positive value")


def nonnegative(name: str, value: Any) -> float:
    """``value`` >= 0 as a float (see :func:`number`)."""
    return number(name, value, minimum=0.0, hint="give 0 for none")


def in_range(name: str, value: float, low: float, high: float, above: bool = False) -> None:
    """Refuse ``value`` outside [low, high] ((low, high] with ``above``): the schema's range, one message
    offline and on the node."""
    if not ((low < value) if above else (low <= value)) or not value <= high:
        raise ParameterError(f"{name} = {value:g}: must be in {'(' if above else '['}{low:g}, {high:g}]; "
                             f"give a value in that range")


def one_of(name: str, value: Any, choices) -> Any:
    """``value`` if it is one of ``choices``, else ParameterError listing them: the schema's choices of a
    string parameter, one message offline and on the node."""
    if value not in choices:
        raise ParameterError(f"{name} = {value!r}: expected one of {', '.join(choices)}")
    return value


def check_keys(section: str, data: Mapping[str, Any], allowed, required=()) -> None:
    """Refuse a non-mapping, a key not in ``allowed`` (listing the known keys) or a missing one."""
    if not isinstance(data, Mapping):
        raise ParameterError(f"{section}: expected a mapping of parameters, got {type(data).__name__}")
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise ParameterError(f"{section}: unknown parameter(s) {unknown} (misspelt?); "
                             f"known are {sorted(allowed)}")
    missing = sorted(set(required) - set(data))
    if missing:
        raise ParameterError(f"{section}: missing parameter(s) {missing}; add them to the YAML file")


def no_limit_if_zero(limit: Any) -> Any:
    """A force limit of 0 (or unset, or infinite) means none: math.inf; any other value is returned as given."""
    if limit is None or (isinstance(limit, (int, float)) and not isinstance(limit, bool)
                         and (limit == 0 or math.isinf(limit))):
        return math.inf
    return limit
