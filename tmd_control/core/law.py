"""The IDA-PBC feedback law (28)/(33) and the baselines, as pure float functions.

Called once per control tick, so these use plain floats and no numpy: a call costs a
few microseconds in CPython (see test/bench/law_cost.py).

    u = beta_delta*δ³ + beta_x1*x1³ + k_delta*δ + k_x1*x1 + c_delta*δ̇ + c_x1*ẋ1,
    δ = x2 - x1
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Callable

from tmd_control.core.params import ControlParams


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


def passive_force(x1: float, x2: float, v1: float, v2: float) -> float:
    """The bare passive TMD, the open loop of the paper: u = 0."""
    return 0.0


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


Law = Callable[[float, float, float, float, float], float]
"""A controller: (x1, x2, ẋ1, ẋ2, ż1) → unsaturated force; ż1 is used by the skyhook only."""


def make_law(control: ControlParams, g: Gains) -> Law:
    """The law ``control.law`` selects, as one function of (x1, x2, ẋ1, ẋ2, ż1)."""
    if control.law == "ida_pbc":
        return lambda x1, x2, v1, v2, z1dot: ida_pbc_force(x1, x2, v1, v2, g)
    if control.law == "passive":
        return lambda x1, x2, v1, v2, z1dot: 0.0
    if control.law == "pd":
        kp, kd = control.kp, control.kd
        return lambda x1, x2, v1, v2, z1dot: pd_force(x1, v1, kp, kd)
    if control.law == "skyhook":
        c = control.c_sky
        return lambda x1, x2, v1, v2, z1dot: skyhook_force(z1dot, c)
    if control.law == "excitation":  # open loop: no feedback; the force is the excitation signal of t
        return lambda x1, x2, v1, v2, z1dot: 0.0
    raise ValueError(f"control.law = {control.law!r} unknown")
