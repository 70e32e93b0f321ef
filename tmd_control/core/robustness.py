"""Robustness of a design to plant-parameter mismatch (issue 10, Section 2); no ROS imports.

The gains are derived from the nominal plant; the true plant has m1, k1, c1, m2, k2, c2
scaled by factors f. The law acts on the true plant's measurements (x1, x2, ẋ1, ẋ2)
(ẋi = pi/mi - ż0 with the *true* masses), so the loop is

    continuous:  A_cl(f) = A(f) + b row Cm(f)           stable iff max Re λ < 0
    sampled:     ZOH of A(f) at control.rate_hz, the gain applied control.delay_steps later,
                 stable iff the spectral radius of the loop matrix < 1 (core/sampled.py).

Margin: spectral abscissa (continuous), spectral radius − 1 (sampled); stable iff < 0.
Only the linear part of the law enters: for cubic springs this is the linearisation at
the origin. All eigenvalue problems are batched (numpy/scipy over a leading axis).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from tmd_control.core import model
from tmd_control.core.sampled import loop_matrix_batch, zoh_discretise_batch

PARAMS = ("m1", "k1", "c1", "m2", "k2", "c2")  #: the six scaled parameters, in this order
KINDS = ("continuous", "sampled")
TOL = 1e-4  #: bisection tolerance on a factor (and on the uniform box fraction)
GRID = 241  #: log-spaced factors per parameter over the span before bisection
INTERIOR_POINTS = 2000  #: random interior points of the box checked against the worst vertex
UNIFORM_GRID = 100  #: box fractions scanned for the first unstable box before bisection
DEFAULT_SPAN = (0.2, 5.0)
DEFAULT_BOX = 0.2
UNIFORM_MAX = 0.99  #: the uniform box is searched up to ±99 % (factors must stay > 0)


def plant_batch(plant, factors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A, Cm) of the linear plant (core/model.py) for each row of factors (n, 6) → (n,4,4) twice."""
    f = np.atleast_2d(np.asarray(factors, dtype=float))
    m1, k1, c1, m2, k2, c2 = (f[:, i] * getattr(plant, p) for i, p in enumerate(PARAMS))
    n = f.shape[0]
    A = np.zeros((n, 4, 4))
    A[:, 0, 2] = 1.0 / m1
    A[:, 1, 3] = 1.0 / m2
    A[:, 2, 0], A[:, 2, 1], A[:, 2, 2], A[:, 2, 3] = -(k1 + k2), k2, -(c1 + c2) / m1, c2 / m2
    A[:, 3, 0], A[:, 3, 1], A[:, 3, 2], A[:, 3, 3] = k2, -k2, c2 / m1, -c2 / m2
    Cm = np.zeros((n, 4, 4))
    Cm[:, 0, 0] = Cm[:, 1, 1] = 1.0
    Cm[:, 2, 2], Cm[:, 3, 3] = 1.0 / m1, 1.0 / m2
    return A, Cm


def state_gain_batch(control, row: np.ndarray, Cm: np.ndarray, plant, factors: np.ndarray) -> np.ndarray:
    """Kx (n, 4) of the law on the true plant: row · Cm(f), or the skyhook's -c_sky p1/m1(f)."""
    if control.law == "skyhook":
        m1 = np.atleast_2d(factors)[:, 0] * plant.m1
        Kx = np.zeros((Cm.shape[0], 4))
        Kx[:, 2] = -control.c_sky / m1
        return Kx
    return np.einsum("j,njk->nk", np.asarray(row, dtype=float), Cm)


def measurement_row(plant, Kx: np.ndarray) -> np.ndarray:
    """The law's gain on the measurements (x1, x2, ẋ1, ẋ2) from its nominal state gain: Kx Cm⁻¹."""
    Cm, _ = model.measurement_matrices(plant)
    return np.asarray(Kx, dtype=float) @ np.linalg.inv(Cm)


class Loop:
    """The design's law applied to scaled plants: margins for batches of factor vectors."""

    def __init__(self, plant, control, row):
        self.plant, self.control, self.row = plant, control, np.asarray(row, dtype=float)

    def margin(self, factors: np.ndarray, kind: str) -> np.ndarray:
        """Margin per row of factors: max Re λ(A_cl) (continuous) or ρ − 1 (sampled)."""
        f = np.atleast_2d(np.asarray(factors, dtype=float))
        A, Cm = plant_batch(self.plant, f)
        Kx = state_gain_batch(self.control, self.row, Cm, self.plant, f)
        if kind == "continuous":
            A_cl = A.copy()
            A_cl[:, 2, :] += Kx
            return np.max(np.linalg.eigvals(A_cl).real, axis=1)
        b = np.zeros((f.shape[0], 4))
        b[:, 2] = 1.0
        Ad, bd = zoh_discretise_batch(A, b, 1.0 / self.control.rate_hz)
        Phi = loop_matrix_batch(Ad, bd, Kx, self.control.delay_steps)
        return np.max(np.abs(np.linalg.eigvals(Phi)), axis=1) - 1.0


def _one_factor(k: int, values: np.ndarray) -> np.ndarray:
    f = np.ones((len(values), len(PARAMS)))
    f[:, k] = values
    return f


def ranges(loop: Loop, kind: str, span: tuple[float, float], grid_points: int = GRID
           ) -> dict[str, list[list[float]]]:
    """Per parameter, the stable intervals of its factor in span (others nominal), edges to TOL.

    A log grid finds every sign change of the margin; each edge is bisected (all edges of
    all parameters at once) and reported on its stable side.
    """
    lo, hi = span
    n = grid_points
    grid = np.geomspace(lo, hi, n)
    ok = loop.margin(np.concatenate([_one_factor(k, grid) for k in range(len(PARAMS))]), kind) < 0
    ok = ok.reshape(len(PARAMS), n)
    brackets = []  # [param, grid index of the change, stable end, unstable end]
    for k in range(len(PARAMS)):
        for i in np.nonzero(ok[k, 1:] != ok[k, :-1])[0]:
            a, b = (grid[i], grid[i + 1]) if ok[k, i] else (grid[i + 1], grid[i])
            brackets.append([k, i, a, b])
    br = np.array(brackets, dtype=float).reshape(-1, 4)
    while len(br) and np.max(np.abs(br[:, 3] - br[:, 2])) > TOL:
        mid = 0.5 * (br[:, 2] + br[:, 3])
        f = np.ones((len(br), len(PARAMS)))
        f[np.arange(len(br)), br[:, 0].astype(int)] = mid
        s = loop.margin(f, kind) < 0
        br[s, 2] = mid[s]
        br[~s, 3] = mid[~s]
    edge = {(int(k), int(i)): float(a) for k, i, a, _ in br}
    out: dict[str, list[list[float]]] = {}
    for k, name in enumerate(PARAMS):
        intervals, start = [], (float(lo) if ok[k, 0] else None)
        for i in range(n - 1):
            if ok[k, i] and not ok[k, i + 1]:
                intervals.append([start, edge[(k, i)]])
                start = None
            elif ok[k, i + 1] and not ok[k, i]:
                start = edge[(k, i)]
        if start is not None:
            intervals.append([start, float(hi)])
        out[name] = intervals
    return out


def box_vertices(p: float) -> np.ndarray:
    """The 64 vertices of the box [1-p, 1+p]^6 (rows in PARAMS order)."""
    return np.array(list(itertools.product((1.0 - p, 1.0 + p), repeat=len(PARAMS))))


def uniform_box(loop: Loop, kind: str, p_max: float = UNIFORM_MAX, grid_points: int = UNIFORM_GRID) -> float:
    """Largest p (to TOL, at most p_max) with every vertex of ±q stable for all q ≤ p (first failure)."""
    grid = np.linspace(0.0, p_max, grid_points)
    V = np.concatenate([box_vertices(p) for p in grid])
    ok = (loop.margin(V, kind) < 0).reshape(len(grid), -1).all(axis=1)
    if not ok[0]:
        return 0.0
    if ok.all():
        return float(p_max)
    i = int(np.argmin(ok))  # first failing grid point
    a, b = grid[i - 1], grid[i]
    while b - a > TOL:
        m = 0.5 * (a + b)
        if np.all(loop.margin(box_vertices(m), kind) < 0):
            a = m
        else:
            b = m
    return float(a)


@dataclass(frozen=True)
class KindReport:
    """Robustness in one sense (continuous or sampled)."""

    ranges: dict
    box_stable: bool
    worst_vertex: dict
    worst_margin: float
    interior_worst_margin: float  #: worst margin over ``interior_points`` random interior points
    uniform_box: float
    interior_points: int = INTERIOR_POINTS

    def as_dict(self) -> dict:
        return {"ranges": self.ranges, "box_stable": self.box_stable,
                "box_worst": {"vertex": self.worst_vertex, "margin": self.worst_margin},
                "uniform_box": self.uniform_box,
                "interior": {"points": self.interior_points, "worst_margin": self.interior_worst_margin}}


@dataclass(frozen=True)
class RobustnessReport:
    span: tuple[float, float]
    box: float
    continuous: KindReport
    sampled: KindReport
    note: str | None
    rate_hz: float = math.nan  #: control.rate_hz of the sampled analysis
    delay_steps: int = 0  #: control.delay_steps of the sampled analysis

    def as_dict(self) -> dict:
        """The ``robustness`` key of ``tmd-design --json``."""
        return {"span": list(self.span), "box": self.box, "continuous": self.continuous.as_dict(),
                "sampled": self.sampled.as_dict(), "note": self.note}


def box_worst(loop: Loop, kind: str, p: float, interior_points: int = INTERIOR_POINTS
              ) -> tuple[np.ndarray, float, float]:
    """(worst vertex factors, its margin, worst margin over random interior points) of the ±p box."""
    V = box_vertices(p)
    m = loop.margin(V, kind)
    i = int(np.argmax(m))
    rng = np.random.default_rng(10)
    interior = loop.margin(rng.uniform(1.0 - p, 1.0 + p, (interior_points, len(PARAMS))), kind)
    return V[i], float(m[i]), float(np.max(interior))


def check_span_box(span: tuple[float, float], box: float) -> None:
    """Raise ValueError for a span or box the analysis cannot use."""
    lo, hi = span
    if not (0 < lo < 1 < hi and math.isfinite(hi)):
        raise ValueError(f"span [{lo:g}, {hi:g}]: need 0 < LO < 1 < HI (factors around nominal), e.g. 0.2 5")
    if not (0 < box < 1):
        raise ValueError(f"box = {box:g}: need 0 < FRACTION < 1 (0.2 means ±20 %)")


def robustness(plant, control, Kx: np.ndarray, span=DEFAULT_SPAN, box: float = DEFAULT_BOX,
               quick: bool = False) -> RobustnessReport:
    """Per-parameter ranges, the ±box result and the largest uniform box, continuous and sampled.

    ``Kx`` is the law's nominal state gain (:meth:`Design.kx`). ``quick`` uses coarser search
    grids (61 factors, 200 interior points, 20 box fractions; edges still bisected to TOL),
    about 5× faster, for the controller node's ``design`` topic.
    """
    grid, n_in, n_uni = (61, 200, 20) if quick else (GRID, INTERIOR_POINTS, UNIFORM_GRID)
    check_span_box(span, box)
    loop = Loop(plant, control, measurement_row(plant, Kx))
    kinds = {}
    for kind in KINDS:
        v, m, mi = box_worst(loop, kind, box, n_in)
        kinds[kind] = KindReport(ranges(loop, kind, span, grid), bool(m < 0), dict(zip(PARAMS, map(float, v))),
                                 m, mi, uniform_box(loop, kind, grid_points=n_uni), n_in)
    note = ("cubic springs: margins are for the linearisation at the origin (cubic terms vanish there)"
            if plant.beta1 > 0 or plant.beta2 > 0 else None)
    return RobustnessReport((float(span[0]), float(span[1])), float(box), kinds["continuous"],
                            kinds["sampled"], note, float(control.rate_hz), int(control.delay_steps))
