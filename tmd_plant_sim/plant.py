"""The nonlinear 2-DOF plant (docs/ida-pbc-spec.md §1), its integrator and the continuous closed loop.

State x = (x1, x2, p1, p2): relative displacements x_i = z_i - z0 and absolute momenta
p_i = m_i ż_i. Inputs: actuator force u (held between control samples), force
disturbance F(t) and floor motion z0(t) with its velocity v0 = ż0(t). No ROS imports.

    ẋ1 = p1/m1 - v0,   ẋ2 = p2/m2 - v0,   δ = x2 - x1
    ṗ1 = -k1 x1 - β1 x1³ + k2 δ + β2 δ³ - c1 ẋ1 + c2 δ̇ + u + F
    ṗ2 = -k2 δ - β2 δ³ - c2 δ̇
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from tmd_control.core import model
from tmd_control.core.law import Law
from tmd_control.core.params import PlantParams
from tmd_control.core.sampled import zoh_discretise

from tmd_plant_sim.disturbances import Profile, Zero

RK4_STABILITY = 2.785  #: RK4 is stable for |hλ| <= 2.785 on the negative real axis
RK4_ACCURACY = 0.5  #: automatic sub-steps keep |hλ| below this
STATE_LIMIT = 1e6  #: |state| beyond this is divergence, not a result


class StepSizeError(ValueError):
    """A fixed integration step that would be numerically unstable for this plant/loop."""


class DivergenceError(RuntimeError):
    """The simulated state became non-finite or absurdly large."""


def rhs(p: PlantParams, x1: float, x2: float, p1: float, p2: float, u: float, F: float,
        v0: float) -> tuple[float, float, float, float]:
    """Time derivative of the plant state (9)-(13) with cubic springs (30)."""
    v1 = p1 / p.m1 - v0
    v2 = p2 / p.m2 - v0
    d = x2 - x1
    s2 = p.k2 * d + p.beta2 * d * d * d + p.c2 * (v2 - v1)  # force of spring 2 + damper 2 on m1
    dp1 = -p.k1 * x1 - p.beta1 * x1 * x1 * x1 - p.c1 * v1 + s2 + u + F
    return v1, v2, dp1, -s2


def hamiltonian(p: PlantParams, x1: float, x2: float, p1: float, p2: float) -> float:
    """Plant energy H (30): ¼(β1 x1⁴ + β2 δ⁴) + ½(k1 x1² + k2 δ² + p1²/m1 + p2²/m2)."""
    d = x2 - x1
    return (0.25 * (p.beta1 * x1 ** 4 + p.beta2 * d ** 4)
            + 0.5 * (p.k1 * x1 ** 2 + p.k2 * d ** 2 + p1 ** 2 / p.m1 + p2 ** 2 / p.m2))


def local_jacobian(p: PlantParams, x1: float, x2: float) -> np.ndarray:
    """Jacobian of the plant at (x1, x2) with u held: linear A with local stiffnesses k + 3βx²."""
    d = x2 - x1
    local = PlantParams(p.m1, p.m2, p.k1 + 3 * p.beta1 * x1 * x1, p.k2 + 3 * p.beta2 * d * d, p.c1, p.c2)
    return model.plant_matrices(local)[0]


def max_eigen_modulus(A: np.ndarray) -> float:
    """Largest |λ| of A [rad/s]."""
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def substeps_for(h: float, lam: float, substeps: int | None, what: str) -> int:
    """Sub-steps per period: checked if given (refuse an unstable step), else automatic."""
    if substeps is None:
        return max(1, math.ceil(h * lam / RK4_ACCURACY))
    if substeps < 1:
        raise StepSizeError(f"substeps = {substeps}: must be >= 1")
    if (h / substeps) * lam > RK4_STABILITY:
        need = math.ceil(h * lam / RK4_STABILITY)
        raise StepSizeError(
            f"RK4 step {h / substeps:.3g} s with |λ|max = {lam:.4g} rad/s of the {what} gives "
            f"h|λ| = {h / substeps * lam:.3g} > {RK4_STABILITY} (unstable); use substeps >= {need} "
            f"or leave substeps unset to choose them automatically")
    return substeps


def rk4_step(f: Callable, t: float, x: tuple, h: float) -> tuple:
    """One classical Runge-Kutta step of ẋ = f(t, x) for a 4-tuple x: the reference RK4 of the project
    (:func:`_rk4_substeps` and :mod:`tmd_plant_sim.batch` are optimised mirrors of it, tested equal)."""
    th = t + 0.5 * h
    k1 = f(t, x)
    k2 = f(th, tuple(x[i] + 0.5 * h * k1[i] for i in range(4)))
    k3 = f(th, tuple(x[i] + 0.5 * h * k2[i] for i in range(4)))
    k4 = f(t + h, tuple(x[i] + h * k3[i] for i in range(4)))
    return tuple(x[i] + h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(4))


TABLE_STEPS = 256  #: steps tabulated at once offline and in lockstep (no deadline: fewer, larger blocks)
#: in real time, tabulated ahead, a part a tick, by :meth:`PlantIntegrator.prepare` after the tick has
#: published: a block costs a fixed part (numpy calls, the Chebyshev recurrence) and a small part per
#: step, so 64 steps keep the cost per step small (test/bench/plant_table.py measures a block)
REALTIME_TABLE_STEPS = 64


class _StepTable:
    """F, z0 and ż0 of a block of steps: at each t_k and at every RK4 stage time of its sub-steps.

    The times are computed exactly as the step computes them (t_k = t0 + k·period,
    t_i = t_k + i·h, t_i + h/2, t_i + h), and :meth:`Profile.table` gives each value bit
    for bit as the profile's scalar call, so a tabulated step equals the step that calls
    the profiles (test_plant tests both).
    """

    def __init__(self, sim: "PlantIntegrator", k0: int, steps: int, at_once: bool = True):
        """Steps k0 .. k0 + steps - 1; ``at_once`` False: computed part by part by :meth:`advance`."""
        self.k0, self.steps = k0, steps
        self._parts = self._fill(sim)
        if at_once:
            self.finish()

    @property
    def ready(self) -> bool:
        return self._parts is None

    def advance(self) -> None:
        """Compute the next part of the table (a few numpy calls); nothing once it is ready."""
        if self._parts is not None and next(self._parts, True):
            self._parts = None

    def finish(self) -> None:
        """Compute what is left of the table."""
        while self._parts is not None:
            self.advance()

    def _fill(self, sim: "PlantIntegrator"):
        """The table in parts (the times; the floor's table; the force's; the floats of each step),
        yielding False between them and True after the last."""
        steps, n = self.steps, sim.substeps
        h = sim.period / n
        t = sim.t0 + np.arange(self.k0, self.k0 + steps) * sim.period
        ti = t[:, None] + np.arange(n) * h
        times = np.concatenate([t, ti.ravel(), (ti + 0.5 * h).ravel(), (ti + h).ravel()])
        unique, where = np.unique(times, return_inverse=True)
        yield False
        z0, v0 = sim.floor.table(unique)
        yield False
        F = sim.force.table(unique)[0]
        F, z0, v0 = F[where], z0[where], v0[where]
        yield False
        self.F, self.z0, self.v0 = F[:steps].tolist(), z0[:steps].tolist(), v0[:steps].tolist()
        F, v0 = F[steps:].reshape(3, steps, n), v0[steps:].reshape(3, steps, n)
        #: per step, per sub-step: (F, ż0) at t_i, t_i + h/2, t_i + h (one conversion to floats for the block)
        self.stages = np.stack([F[0], v0[0], F[1], v0[1], F[2], v0[2]], axis=-1).tolist()
        yield True


def _rk4_substeps(p: PlantParams, x: tuple, u: float, h: float, stages) -> tuple:
    """An optimised mirror of :func:`rk4_step` of :func:`rhs` over the sub-steps of one period, written out.

    The same operations in the same order as those two functions (so the same floats),
    with F and ż0 at each stage given (``stages``: (F, ż0) at t_i, t_i + h/2, t_i + h).
    """
    m1, m2, nk1, k2, c1, c2, b1, b2 = p.m1, p.m2, -p.k1, p.k2, p.c1, p.c2, p.beta1, p.beta2
    hh, h6 = 0.5 * h, h / 6.0
    x1, x2, p1, p2 = x
    for Fa, va, Fb, vb, Fc, vc in stages:
        # k1 = rhs(x) at t_i
        a1 = p1 / m1 - va
        a2 = p2 / m2 - va
        d = x2 - x1
        s2 = k2 * d + b2 * d * d * d + c2 * (a2 - a1)
        a3 = nk1 * x1 - b1 * x1 * x1 * x1 - c1 * a1 + s2 + u + Fa
        a4 = -s2
        # k2 at t_i + h/2, x + h/2 k1
        y1, y2, y3, y4 = x1 + hh * a1, x2 + hh * a2, p1 + hh * a3, p2 + hh * a4
        e1 = y3 / m1 - vb
        e2 = y4 / m2 - vb
        d = y2 - y1
        s2 = k2 * d + b2 * d * d * d + c2 * (e2 - e1)
        e3 = nk1 * y1 - b1 * y1 * y1 * y1 - c1 * e1 + s2 + u + Fb
        e4 = -s2
        # k3 at t_i + h/2, x + h/2 k2
        y1, y2, y3, y4 = x1 + hh * e1, x2 + hh * e2, p1 + hh * e3, p2 + hh * e4
        g1 = y3 / m1 - vb
        g2 = y4 / m2 - vb
        d = y2 - y1
        s2 = k2 * d + b2 * d * d * d + c2 * (g2 - g1)
        g3 = nk1 * y1 - b1 * y1 * y1 * y1 - c1 * g1 + s2 + u + Fb
        g4 = -s2
        # k4 at t_i + h, x + h k3
        y1, y2, y3, y4 = x1 + h * g1, x2 + h * g2, p1 + h * g3, p2 + h * g4
        q1 = y3 / m1 - vc
        q2 = y4 / m2 - vc
        d = y2 - y1
        s2 = k2 * d + b2 * d * d * d + c2 * (q2 - q1)
        q3 = nk1 * y1 - b1 * y1 * y1 * y1 - c1 * q1 + s2 + u + Fc
        q4 = -s2
        x1 = x1 + h6 * (a1 + 2 * e1 + 2 * g1 + q1)
        x2 = x2 + h6 * (a2 + 2 * e2 + 2 * g2 + q2)
        p1 = p1 + h6 * (a3 + 2 * e3 + 2 * g3 + q3)
        p2 = p2 + h6 * (a4 + 2 * e4 + 2 * g4 + q4)
    return x1, x2, p1, p2


def _local_norm_bound(p: PlantParams, x1: float, x2: float) -> float:
    """An upper bound of |λ|max of :func:`local_jacobian`: its ∞-norm (largest absolute row sum), rounded up."""
    d = x2 - x1
    K1, K2 = abs(p.k1 + 3 * p.beta1 * x1 * x1), abs(p.k2 + 3 * p.beta2 * d * d)
    c1, c2 = abs(p.c1), abs(p.c2)
    rows = (1 / p.m1, 1 / p.m2, abs(K1 + K2) + K2 + (c1 + c2) / p.m1 + c2 / p.m2, 2 * K2 + c2 / p.m1 + c2 / p.m2)
    return max(rows) * (1 + 1e-9)


INTEGRATORS = ("rk4", "exact")  #: PlantIntegrator's integrators (the values of sim.integrator)


class PlantIntegrator:
    """The plant advanced one control period at a time with the force held (ZOH).

    ``integrator`` 'rk4' (any plant) or 'exact' (linear plant only: e^{A h} with u, F and
    v0 held over each sub-step, F and v0 taken at the sub-step's midpoint).

    It owns the simulated clock: step ``k`` (periods integrated so far) and t = t0 + k·period.
    """

    def __init__(self, plant: PlantParams, period: float, floor: Profile | None = None,
                 force: Profile | None = None, x0=(0.0, 0.0, 0.0, 0.0), substeps: int | None = None,
                 integrator: str = "rk4", t0: float = 0.0):
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator = {integrator!r}: expected one of {', '.join(INTEGRATORS)}")
        if integrator == "exact" and plant.cubic:
            raise ValueError("integrator 'exact' is for the linear plant; use rk4 with cubic springs")
        self.plant, self.period, self.integrator = plant, period, integrator
        self.floor = floor or Zero()
        self.force = force or Zero()
        self.state = tuple(float(v) for v in x0)
        self.t0 = t0
        self.k = 0  #: periods integrated so far
        self._given_substeps = substeps
        self._lam0 = max_eigen_modulus(model.plant_matrices(plant)[0])
        self.substeps = substeps_for(period, self._lam0, substeps, "open-loop plant")
        if integrator == "exact":
            A, b, d = model.plant_matrices(plant)
            self._Ad, Bd = zoh_discretise(A, np.column_stack([b, d]), period / self.substeps)
            self._Bu, self._Bv = Bd[:, 0], Bd[:, 1]
        self._table: _StepTable | None = None
        self._next: _StepTable | None = None  #: the block after _table, begun by prepare()
        #: steps of disturbance per table block: :data:`REALTIME_TABLE_STEPS` in real time (each block
        #: computed ahead by :meth:`prepare`, a part a tick), :data:`TABLE_STEPS` offline and in lockstep
        #: (the values are the same)
        self.table_steps = REALTIME_TABLE_STEPS

    @property
    def t(self) -> float:
        """Simulated time t0 + k·period [s] (a product, no drift from repeated addition)."""
        return self.t0 + self.k * self.period

    def _row(self, k: int) -> tuple["_StepTable", int]:
        """The tabulated disturbances holding step k, and k's row in them (the next block that
        :meth:`prepare` began, finished now if it is not ready, or a new one)."""
        tab = self._table
        if tab is None or not tab.k0 <= k < tab.k0 + tab.steps:
            nxt, self._next = self._next, None
            if nxt is not None and nxt.k0 == k:
                nxt.finish()
                tab = self._table = nxt
            else:
                tab = self._table = _StepTable(self, k, self.table_steps)
        return tab, k - tab.k0

    def prepare(self) -> None:
        """A real-time tick's work off its deadline, called after it published: one part of the
        next block of disturbances (:class:`_StepTable`), so that no tick pays for a whole block."""
        tab, _ = self._row(self.k)
        end = tab.k0 + tab.steps
        if self._next is None or self._next.k0 != end:
            self._next = _StepTable(self, end, self.table_steps, at_once=False)
        self._next.advance()

    def measure(self) -> tuple[float, float, float, float]:
        """Relative (x1, x2, ẋ1, ẋ2) now, as the sensors see them."""
        x1, x2, p1, p2 = self.state
        tab, j = self._row(self.k)
        v0 = tab.v0[j]
        return x1, x2, p1 / self.plant.m1 - v0, p2 / self.plant.m2 - v0

    def absolute(self) -> tuple[float, float, float, float, float, float]:
        """(z0, z1, z2, ż0, ż1, ż2) now."""
        x1, x2, p1, p2 = self.state
        tab, j = self._row(self.k)
        z0, v0 = tab.z0[j], tab.v0[j]
        return z0, x1 + z0, x2 + z0, v0, p1 / self.plant.m1, p2 / self.plant.m2

    def force_now(self) -> float:
        """The force disturbance F at t_k [N]."""
        tab, j = self._row(self.k)
        return tab.F[j]

    def _n_sub(self) -> int:
        if not self.plant.cubic:
            return self.substeps
        p, (x1, x2) = self.plant, self.state[:2]
        bound = _local_norm_bound(p, x1, x2)
        if self._given_substeps is None:
            if max(1, math.ceil(self.period * max(bound, self._lam0) / RK4_ACCURACY)) == self.substeps:
                return self.substeps  # |λ|max <= bound: the exact modulus gives the same count
        elif (self.period / self._given_substeps) * bound <= RK4_STABILITY:
            return self._given_substeps  # stable by the bound, so the check below would pass
        lam = max_eigen_modulus(local_jacobian(p, x1, x2))
        return substeps_for(self.period, max(lam, self._lam0), self._given_substeps, "plant (local)")

    def advance(self, u: float) -> tuple[float, float, float, float]:
        """Integrate one period with u held; returns the new state."""
        n = self._n_sub()
        h = self.period / n
        x = self.state
        t = self.t
        if self.integrator == "rk4" and n == self.substeps:
            tab, j = self._row(self.k)
            x = _rk4_substeps(self.plant, x, u, h, tab.stages[j])
        else:
            for i in range(n):
                ti = t + i * h
                x = self._rk4(x, ti, h, u) if self.integrator == "rk4" else self._exact(x, ti, h, u)
        self.k += 1
        if not (abs(x[0]) < STATE_LIMIT and abs(x[1]) < STATE_LIMIT and abs(x[2]) < STATE_LIMIT
                and abs(x[3]) < STATE_LIMIT):  # also false for NaN and ±inf
            raise DivergenceError(f"plant state diverged at t = {self.t:.6g} s: state = {x}; "
                                  f"check the design's sampled-data stability and the force limit")
        self.state = x
        return x

    def _rk4(self, x, t, h, u):
        p, fl, fo = self.plant, self.floor, self.force
        return rk4_step(lambda ti, xi: rhs(p, *xi, u, fo.value(ti), fl.rate(ti)), t, x, h)

    def _exact(self, x, t, h, u):
        th = t + 0.5 * h
        F, v0 = self.force.value(th), self.floor.rate(th)
        return tuple(self._Ad @ np.asarray(x) + self._Bu * (u + F) + self._Bv * v0)


def simulate_continuous(plant: PlantParams, law: Law, duration: float, h: float, *,
                        floor: Profile | None = None, force: Profile | None = None,
                        x0=(0.0, 0.0, 0.0, 0.0), Kx: np.ndarray | None = None,
                        check_step: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The continuous closed loop (law evaluated in every RK4 stage), fixed step h.

    The step is checked against the stiffness of the closed loop (``Kx`` its linear
    state gain): an unstable step is refused with StepSizeError. Returns (t, state).
    """
    fl, fo = floor or Zero(), force or Zero()
    if check_step and Kx is not None:
        A_cl = model.closed_loop_matrices(plant, Kx, 0.0)[0]
        substeps_for(h, max_eigen_modulus(A_cl), 1, "continuous closed loop")
    m1, m2 = plant.m1, plant.m2

    def f(t, x):
        v0 = fl.rate(t)
        u = law(t, x[0], x[1], x[2] / m1 - v0, x[3] / m2 - v0, x[2] / m1)
        return rhs(plant, *x, u, fo.value(t), v0)

    n = int(round(duration / h))
    out = np.empty((n + 1, 4))
    x = tuple(float(v) for v in x0)
    out[0] = x
    for k in range(n):
        x = rk4_step(f, k * h, x, h)
        out[k + 1] = x
    return np.arange(n + 1) * h, out
