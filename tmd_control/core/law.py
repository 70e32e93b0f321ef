"""The IDA-PBC feedback law (28)/(33) and the baselines, as pure float functions, and the
registry :data:`LAWS` that is the one definition of every law the loop can run.

Called once per control tick, so these use plain floats and no numpy: the IDA-PBC law
costs about 0.2 µs per call in CPython (see test/bench/law_cost.py).

    u = beta_delta*δ³ + beta_x1*x1³ + k_delta*δ + k_x1*x1 + c_delta*δ̇ + c_x1*ẋ1,
    δ = x2 - x1

A law is a function ``law(t, x1, x2, ẋ1, ẋ2, ż1) -> u`` of the sample time t [s], the
relative measurements and the absolute main-mass velocity ż1 (which only the simulation
knows; the rig passes NaN). Adding a law is one :class:`LawSpec` entry in :data:`LAWS`:
its force function, its linear state-feedback row (for the sampled-data and frequency
analysis), its parameters and whether the rig can run it.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Callable

from tmd_control.core.errors import ParameterError, one_of

Control = Any
"""A :class:`tmd_control.core.params.ControlParams` (params builds on this module, so it is not imported)."""


@dataclass(frozen=True, slots=True)
class Gains:
    """Coefficients of the relative-measurement feedback (28) (linear) and (33) (cubic)."""

    beta_delta: float  #: β2 (r1/r2 - 1), on δ³ (33)
    beta_x1: float  #: -(r1 β1a - β1), on x1³ (33)
    k_delta: float  #: k2 (r1/r2 - 1), on δ (28)
    k_x1: float  #: k1 - r1 k1a, on x1 (28)
    c_delta: float  #: (1 - r1/r2) c2 - 2 c4a/r2, on δ̇ (28)
    c_x1: float  #: c1 - c1a, on ẋ1 (28)

    def as_dict(self) -> dict[str, float]:
        """The six gains by name, for JSON and the ``design`` topic."""
        return asdict(self)

    def measurement_row(self) -> tuple[float, float, float, float]:
        """Linear part as a row on (x1, x2, ẋ1, ẋ2): u_lin = row · (x1, x2, ẋ1, ẋ2)."""
        return (self.k_x1 - self.k_delta, self.k_delta, self.c_x1 - self.c_delta, self.c_delta)


def ida_pbc_force(x1: float, x2: float, v1: float, v2: float, g: Gains) -> float:
    """IDA-PBC force (28)/(33) from relative displacements x1, x2 and velocities v1, v2."""
    d = x2 - x1
    dv = v2 - v1
    return (g.beta_delta * d * d * d + g.beta_x1 * x1 * x1 * x1
            + g.k_delta * d + g.k_x1 * x1 + g.c_delta * dv + g.c_x1 * v1)


def pd_force(x1: float, v1: float, kp: float, kd: float) -> float:
    """Relative PD on the main mass (paper Section 2): u = -kp x1 - kd ẋ1."""
    return -kp * x1 - kd * v1


def skyhook_force(z1_dot: float, c_sky: float) -> float:
    """Ideal skyhook (Karnopp 1974), simulation only: u = -c_sky ż1 (absolute velocity)."""
    return -c_sky * z1_dot


def saturate(u: float, limit: float) -> tuple[float, bool]:
    """Clamp u to [-limit, limit]; return (force, saturated). A non-finite u gives (0.0, True)."""
    if u > limit:
        return limit, True
    if u < -limit:
        return -limit, True
    if u != u:  # NaN (±inf was clamped above): never pass a non-finite force on
        return 0.0, True
    return u, False


Law = Callable[[float, float, float, float, float, float], float]
"""A controller: (t, x1, x2, ẋ1, ẋ2, ż1) → unsaturated force; ż1 is used by the skyhook only."""

Row = tuple[tuple[float, float, float, float], float]
"""Linear state feedback u = row · (x1, x2, ẋ1, ẋ2) + c_abs ż1, as (row, c_abs)."""


@dataclass(frozen=True)
class LawParam:
    """A parameter of one law: its key in the ``control`` section, default, meaning, least value."""

    key: str
    description: str
    default: float = 0.0
    minimum: float = 0.0


@dataclass(frozen=True)
class LawSpec:
    """One control law: what it computes, its linearisation, its parameters, where it runs."""

    name: str  #: the value of control.law
    summary: str  #: one line for parameter descriptions and reports
    force: Callable[[Control, Gains], Law]  #: the force function for these parameters
    row: Callable[[Control, Gains], Row]  #: its linear state-feedback row
    params: tuple[LawParam, ...] = ()
    rig_refusal: str | None = None  #: why the rig cannot run it (None: it can)


def _ida_pbc(control: Control, g: Gains) -> Law:
    return lambda t, x1, x2, v1, v2, z1dot: ida_pbc_force(x1, x2, v1, v2, g)


def _pd(control: Control, g: Gains) -> Law:
    kp, kd = control.kp, control.kd
    return lambda t, x1, x2, v1, v2, z1dot: pd_force(x1, v1, kp, kd)


def _skyhook(control: Control, g: Gains) -> Law:
    c = control.c_sky
    return lambda t, x1, x2, v1, v2, z1dot: skyhook_force(z1dot, c)


def _excitation(control: Control, g: Gains) -> Law:
    if control.excitation is None:
        raise ParameterError("control.law = 'excitation' needs the excitation.* parameters "
                             "(at least excitation.amplitude > 0 [N]); see config/identify.yaml")
    u = control.excitation.signal(control.rate_hz)  # ExcitationParams (tmd_control.core.excitation)
    return lambda t, x1, x2, v1, v2, z1dot: u(t)


LAWS: dict[str, LawSpec] = {spec.name: spec for spec in (
    LawSpec("ida_pbc", "IDA-PBC (28)/(33) with the design's gains",
            _ida_pbc, lambda c, g: (g.measurement_row(), 0.0)),
    LawSpec("passive", "the bare passive TMD, u = 0",
            lambda c, g: (lambda t, x1, x2, v1, v2, z1dot: 0.0),
            lambda c, g: ((0.0, 0.0, 0.0, 0.0), 0.0)),
    LawSpec("pd", "relative PD baseline u = -kp x1 - kd ẋ1",
            _pd, lambda c, g: ((-c.kp, 0.0, -c.kd, 0.0), 0.0),
            (LawParam("kp", "relative PD stiffness [N/m] (law pd)"),
             LawParam("kd", "relative PD damping [N s/m] (law pd)"))),
    LawSpec("skyhook", "ideal skyhook u = -c_sky ż1 (simulation only)",
            _skyhook, lambda c, g: ((0.0, 0.0, 0.0, 0.0), -c.c_sky),
            (LawParam("c_sky", "ideal skyhook damper [N s/m] (law skyhook, simulation only)"),),
            rig_refusal=("control.law = 'skyhook' needs the absolute velocity ż1, which the rig does not "
                         "measure: it is for simulation only, so run ida_pbc on the rig")),
    LawSpec("excitation", "open loop: u = the excitation signal of the sample time (identification, "
            "needs excitation.*)", _excitation, lambda c, g: ((0.0, 0.0, 0.0, 0.0), 0.0)),
)}
"""Every law by name: the definition of every law. :mod:`tmd_plant_sim.batch` holds an optimised
mirror of the IDA-PBC force (vectorised over lanes), kept equal to it by test_batch."""


def law_spec(name: str) -> LawSpec:
    """The registry entry of law ``name``; raises ParameterError listing the known laws."""
    return LAWS[one_of("control.law", name, LAWS)]  # the schema's message for control.law's choices


def law_params() -> tuple[LawParam, ...]:
    """The parameters of every law, each once, in registry order."""
    seen: dict[str, LawParam] = {}
    for spec in LAWS.values():
        for p in spec.params:
            seen.setdefault(p.key, p)
    return tuple(seen.values())


def make_law(control: Control, g: Gains | None) -> Law:
    """The law ``control.law`` selects, as one function of (t, x1, x2, ẋ1, ẋ2, ż1)."""
    return law_spec(control.law).force(control, g)


def state_feedback_row(control: Control, g: Gains | None) -> Row:
    """Linear part of the selected law as (row on (x1, x2, ẋ1, ẋ2), coefficient on ż1)."""
    return law_spec(control.law).row(control, g)
