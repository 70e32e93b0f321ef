"""Sampled-data loop: the plant discretised exactly with zero-order hold (docs/ida-pbc-spec.md §6).

The controller samples the measurements at t_k = k Ts and the force computed from
sample k is applied, held, over [t_{k+d}, t_{k+d+1}) (d = ``delay_steps``). Then

    x[k+1] = Ad x[k] + Bd u[k - d],   u[k] = Kx x[k] (+ Kv v0[k]),

with Ad = e^{A Ts}, Bd = ∫0^Ts e^{A s} ds b. The loop is stable iff the spectral radius
of its transition matrix is < 1. Continuous-time passivity says nothing about this.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm


def zoh_discretise(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation: (e^{A Ts}, ∫0^Ts e^{A s} ds B) via one block exponential."""
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B[:, None]
    n, m = A.shape[0], B.shape[1]
    blk = np.zeros((n + m, n + m))
    blk[:n, :n] = A
    blk[:n, n:] = B
    E = expm(blk * Ts)
    return E[:n, :n], E[:n, n:]


def loop_matrix(Ad: np.ndarray, bd: np.ndarray, Kx: np.ndarray, delay_steps: int) -> np.ndarray:
    """Transition matrix of (x[k], q1..qd), q_i = u computed i samples ago, d = delay_steps."""
    n, d = Ad.shape[0], delay_steps
    bd = np.asarray(bd, dtype=float).reshape(n)
    if d == 0:
        return Ad + np.outer(bd, Kx)
    Phi = np.zeros((n + d, n + d))
    Phi[:n, :n] = Ad
    Phi[:n, n + d - 1] = bd  # the force computed d samples ago is the one applied now
    Phi[n, :n] = Kx  # q1 <- u computed now
    for i in range(1, d):
        Phi[n + i, n + i - 1] = 1.0  # q_{i+1} <- q_i
    return Phi


def expm_batch(X: np.ndarray, order: int = 16) -> np.ndarray:
    """e^X for a stack (..., n, n): scaling and squaring with a Taylor series (‖X/2^s‖₁ ≤ 0.25).

    One numpy pass for the whole stack (scipy's expm loops over the stack in Python).
    """
    X = np.asarray(X, dtype=float)
    norm = float(np.max(np.sum(np.abs(X), axis=-2))) if X.size else 0.0
    s = max(0, int(np.ceil(np.log2(norm / 0.25)))) if norm > 0.25 else 0
    Y = X / 2.0 ** s
    E = term = np.broadcast_to(np.eye(X.shape[-1]), X.shape).copy()
    for k in range(1, order + 1):
        term = term @ Y / k
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


def zoh_discretise_batch(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Batched :func:`zoh_discretise` for A (k, n, n), B (k, n): (Ad (k, n, n), bd (k, n))."""
    k, n = A.shape[0], A.shape[1]
    blk = np.zeros((k, n + 1, n + 1))
    blk[:, :n, :n] = A * Ts
    blk[:, :n, n] = np.asarray(B, dtype=float) * Ts
    E = expm_batch(blk)
    return E[:, :n, :n], E[:, :n, n]


def loop_matrix_batch(Ad: np.ndarray, bd: np.ndarray, Kx: np.ndarray, delay_steps: int) -> np.ndarray:
    """Batched :func:`loop_matrix`: Ad (k, n, n), bd (k, n), Kx (k, n) → (k, n+d, n+d).

    Ad and bd may also be one plant's (n, n) and (n,), shared by k gain rows Kx (k, n).
    """
    k, n, d = Kx.shape[0], Kx.shape[1], delay_steps
    Ad, bd = np.broadcast_to(Ad, (k, n, n)), np.broadcast_to(bd, (k, n))
    if d == 0:
        return Ad + bd[:, :, None] * Kx[:, None, :]
    Phi = np.zeros((k, n + d, n + d))
    Phi[:, :n, :n] = Ad
    Phi[:, :n, n + d - 1] = bd
    Phi[:, n, :n] = Kx
    for i in range(1, d):
        Phi[:, n + i, n + i - 1] = 1.0
    return Phi


def spectral_radius(M: np.ndarray) -> float:
    """Largest eigenvalue modulus of M."""
    return float(np.max(np.abs(np.linalg.eigvals(M))))


@dataclass(frozen=True)
class SampledReport:
    """Stability of the sampled-data loop at one rate and delay."""

    rate_hz: float  #: control rate fs [Hz]
    delay_steps: int  #: whole samples of delay d
    spectral_radius: float  #: ρ of the loop matrix; stable iff ρ < 1
    stable: bool  #: ρ < 1
    margin: float  #: 1 - ρ
    decay_rate: float  #: -fs ln ρ [1/s], the slowest decay rate of the sampled loop
    max_stable_delay_steps: int | None  #: largest d' with every delay 0..d' stable (None: not even 0)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


MAX_DELAY_SEARCH = 50  #: delays searched for max_stable_delay_steps


def sampled_stability(A: np.ndarray, b: np.ndarray, Kx: np.ndarray, rate_hz: float,
                      delay_steps: int) -> SampledReport:
    """Spectral radius at (rate_hz, delay_steps) and the largest stable delay at rate_hz."""
    Ad, bd = zoh_discretise(A, b, 1.0 / rate_hz)
    radii = {}

    def rho(d: int) -> float:
        if d not in radii:
            radii[d] = spectral_radius(loop_matrix(Ad, bd, Kx, d))
        return radii[d]

    max_ok: int | None = None
    for d in range(MAX_DELAY_SEARCH + 1):
        if rho(d) >= 1.0:
            break
        max_ok = d
    r = rho(delay_steps)
    decay = -rate_hz * float(np.log(r)) if r > 0 else float("inf")
    return SampledReport(rate_hz, delay_steps, r, bool(r < 1.0), 1.0 - r, decay, max_ok)
