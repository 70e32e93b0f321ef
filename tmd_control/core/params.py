"""Parameter sets of the plant, the IDA-PBC design and the control loop (no ROS imports).

One place turns plain dicts (from a ROS YAML parameter file or from ROS parameters)
into frozen dataclasses, and checks each value's type and range. Design conditions of
the paper (Cd > 0, ...) are checked later, in :mod:`tmd_control.design`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any, Mapping


class ParameterError(ValueError):
    """A parameter is missing, of the wrong type, non-finite or out of range."""


def number(name: str, value: Any, *, minimum: float | None = None, strict: bool = False,
           integer: bool = False, hint: str = "") -> Any:
    """``value`` as a finite float (an int with ``integer``), >= ``minimum`` (> with ``strict``).

    The one validation rule of every numeric parameter (plant, design, control, rig,
    disturbances); raises ParameterError naming ``name``, the value, the rule and what to do.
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


def _number(section: str, key: str, value: Any) -> float:
    return number(f"{section}.{key}", value)


def _positive(section: str, key: str, value: Any) -> float:
    return number(f"{section}.{key}", value, minimum=0.0, strict=True, hint="give a positive value")


def _nonnegative(section: str, key: str, value: Any) -> float:
    return number(f"{section}.{key}", value, minimum=0.0, hint="give 0 for none")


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


def nest(values: Mapping[str, Any]) -> dict[str, Any]:
    """Flat ROS parameter values to sections: {'plant.m1': 10.0, 'autostart': True} →
    {'plant': {'m1': 10.0}, 'autostart': True}."""
    out: dict[str, Any] = {}
    for name, value in values.items():
        section, dot, key = name.partition(".")
        if dot:
            out.setdefault(section, {})[key] = value
        else:
            out[name] = value
    return out


@dataclass(frozen=True)
class PlantParams:
    """The 2-DOF plant of Figure 4 (docs/ida-pbc-spec.md §1), SI units."""

    m1: float  #: main mass [kg]
    m2: float  #: TMD mass [kg]
    k1: float  #: floor-to-main-mass spring [N/m]
    k2: float  #: main-mass-to-TMD spring [N/m]
    c1: float  #: floor-to-main-mass damper [N s/m]
    c2: float  #: main-mass-to-TMD damper [N s/m]
    beta1: float = 0.0  #: cubic term of spring 1 [N/m^3] (Section 5)
    beta2: float = 0.0  #: cubic term of spring 2 [N/m^3] (Section 5)

    @property
    def cubic(self) -> bool:
        """True when either spring has a cubic term (Section 5, Theorem 2)."""
        return self.beta1 > 0.0 or self.beta2 > 0.0

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "PlantParams":
        names = {f.name for f in fields(cls)}
        check_keys("plant", data, names, {"m1", "m2", "k1", "k2", "c1", "c2"})
        values = {k: _positive("plant", k, data[k]) for k in ("m1", "m2", "k1", "k2", "c1", "c2")}
        for k in ("beta1", "beta2"):
            values[k] = _nonnegative("plant", k, data.get(k, 0.0))
        return cls(**values)


PAPER_PLANT = PlantParams(m1=10.0, m2=0.2, k1=10.0, k2=3.0, c1=10.0, c2=2.0)
"""The paper's plant (Section 4.4, Figure 6; k2 = 50 for Figure 7): the schema's defaults."""


@dataclass(frozen=True)
class DesignParams:
    """Free parameters of the desired skyhook system (docs/ida-pbc-spec.md §2).

    With ``use_recommended`` c4a = -c2 r1 (26) and k1a = k1/r1 (29) are filled in by
    :func:`tmd_control.design.derive`; then c4a and k1a here are None.
    """

    r1: float  #: m1a/m1, desired-to-actual main mass ratio (> 0)
    r2: float  #: m2a/m2, desired-to-actual TMD mass ratio (> 0)
    c1a: float  #: desired floor damper [N s/m]
    c4a: float | None = None  #: desired TMD skyhook damper [N s/m], may be negative
    k1a: float | None = None  #: desired floor spring [N/m] (> 0)
    beta1a: float = 0.0  #: desired cubic term of spring 1 [N/m^3] (> 0 in the cubic case)
    use_recommended: bool = True  #: set c4a = -c2 r1 (26) and k1a = k1/r1 (29)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "DesignParams":
        names = {f.name for f in fields(cls)}
        check_keys("design", data, names, {"r1", "r2", "c1a"})
        rec = data.get("use_recommended", True)
        if not isinstance(rec, bool):
            raise ParameterError(f"design.use_recommended = {rec!r}: expected true or false")
        values: dict[str, Any] = {"use_recommended": rec}
        for k in ("r1", "r2", "c1a"):
            values[k] = _number("design", k, data[k])
        for k in ("c4a", "k1a"):
            v = data.get(k)
            if v is None or (isinstance(v, float) and math.isnan(v)):
                values[k] = None  # unset (a ROS parameter left at its NaN default)
            else:
                values[k] = _number("design", k, v)
        values["beta1a"] = _number("design", "beta1a", data.get("beta1a", 0.0))
        if not rec:
            missing = [k for k in ("c4a", "k1a") if values[k] is None]
            if missing:
                raise ParameterError(
                    f"design: use_recommended is false, so {missing} must be given; "
                    f"set them or set use_recommended: true")
        return cls(**values)


LOOP_KEYS = ("mode", "sensor_timeout", "max_stamp_skew", "max_future_stamp", "max_position", "max_velocity")
"""control.* keys the controller's loop reads (:func:`tmd_control.core.controller.active_from_params`),
not the design: accepted in a parameter file, not part of ControlParams."""

NODE_SECTIONS = ("realtime", "tuning", "safety", "autostart")
"""Other entries of the controller's parameter file: node settings, not the design."""


@dataclass(frozen=True)
class ControlParams:
    """The sampled control loop: rate, delay, limits and which law runs.

    ``law`` and the law parameters (kp, kd, c_sky) are those of the registry
    :data:`tmd_control.core.law.LAWS`; a new law's parameter is a field here too.
    """

    rate_hz: float = 1000.0  #: control rate [Hz]
    delay_steps: int = 1  #: whole samples between the sensor sample and the force it produces
    force_limit: float = 100.0  #: actuator saturation |u| <= force_limit [N]
    law: str = "ida_pbc"  #: a name of tmd_control.core.law.LAWS
    kp: float = 0.0  #: relative PD stiffness [N/m] (law 'pd')
    kd: float = 0.0  #: relative PD damping [N s/m] (law 'pd')
    c_sky: float = 0.0  #: ideal skyhook damper [N s/m] (law 'skyhook', simulation only)
    min_box: float = 0.0  #: the sampled loop must survive ±min_box on m1..c2 at once (0 = off)
    excitation: Any = None  #: ExcitationParams of law 'excitation' (section excitation.*), else None

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "ControlParams":
        from tmd_control.core.law import law_params, law_spec  # law imports this module

        names = {f.name for f in fields(cls)} - {"excitation"}
        check_keys("control", data, names | set(LOOP_KEYS))
        values: dict[str, Any] = {}
        if "rate_hz" in data:
            values["rate_hz"] = _positive("control", "rate_hz", data["rate_hz"])
        if "delay_steps" in data:
            values["delay_steps"] = number("control.delay_steps", data["delay_steps"], minimum=0, integer=True)
        if "force_limit" in data:
            values["force_limit"] = _positive("control", "force_limit", data["force_limit"])
        if "law" in data:
            values["law"] = law_spec(data["law"]).name
        for p in law_params():
            if p.key in data:
                values[p.key] = number(f"control.{p.key}", data[p.key], minimum=p.minimum)
        if "min_box" in data:
            b = number("control.min_box", data["min_box"], minimum=0.0)
            if not b < 1.0:
                raise ParameterError(f"control.min_box = {b:g}: must be in [0, 1) (a fraction: 0.2 means ±20 % "
                                     f"on every plant parameter); give e.g. 0.2, or 0 to turn the check off")
            values["min_box"] = b
        return cls(**values)


@dataclass(frozen=True)
class Config:
    """Everything one controller parameter file describes."""

    plant: PlantParams
    design: DesignParams
    control: ControlParams


def config_from_dict(params: Mapping[str, Any]) -> Config:
    """Build a Config from the ``ros__parameters`` mapping (sections plant, design, control).

    A section or key that is not known is refused with the known ones listed.
    """
    if not isinstance(params, Mapping):
        raise ParameterError(f"parameters: expected a mapping, got {type(params).__name__}")
    for section in ("plant", "design"):
        if section not in params:
            raise ParameterError(f"missing section '{section}' in ros__parameters; "
                                 f"see config/controller.yaml for the layout")
    check_keys("ros__parameters", params, ("plant", "design", "control", "excitation") + NODE_SECTIONS)
    control = ControlParams.from_dict(params.get("control", {}) or {})
    if control.law == "excitation":  # open loop: refused unless excitation.* is set (amplitude > 0)
        from tmd_control.core.excitation import ExcitationParams  # excitation imports this module

        control = replace(control, excitation=ExcitationParams.from_dict(params.get("excitation") or {}))
    return Config(PlantParams.from_dict(params["plant"]), DesignParams.from_dict(params["design"]), control)


def load_yaml(path: str, node_name: str = "tmd_controller") -> dict:
    """Read a ROS 2 parameter file and return ``node_name``'s ``ros__parameters`` mapping.

    Accepts ``node_name``, ``/node_name`` or the wildcard ``/**`` as the top-level key.
    """
    import yaml  # local import: the pure core stays importable without PyYAML

    try:
        with open(path, encoding="utf-8") as f:
            doc = yaml.safe_load(f)
    except OSError as e:
        raise ParameterError(f"cannot read parameter file {path!r}: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise ParameterError(f"parameter file {path!r} is not valid YAML: {e}") from None
    if not isinstance(doc, dict):
        raise ParameterError(f"parameter file {path!r}: expected a mapping with a '{node_name}' key")
    for key in (node_name, "/" + node_name, "/**"):
        if key in doc:
            section = doc[key]
            if not isinstance(section, dict) or "ros__parameters" not in section:
                raise ParameterError(f"parameter file {path!r}: '{key}' has no 'ros__parameters'")
            return section["ros__parameters"] or {}
    raise ParameterError(f"parameter file {path!r}: no '{node_name}' section (found {sorted(doc)}); "
                         f"the file must look like '{node_name}: ros__parameters: ...'")
