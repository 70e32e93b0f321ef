"""A sum of cosines and its rate as piecewise Chebyshev interpolants on fixed blocks of time (no ROS).

For Σ a_i cos(ω_i τ + φ_i) with |ω_i| ≤ ω_max, block m is τ ∈ [m T_b, (m+1) T_b), of centre
c_m = (m + ½) T_b and half-length L = T_b / 2. On it, with x = (τ - c_m) / L ∈ [-1, 1], each
cosine is cos(ω_i L x + ψ_i), whose Chebyshev coefficients are bounded by 2 |J_k(ω_i L)|
(Jacobi-Anger) ≤ 2 (ω_max L / 2)^k / k!. The interpolant p_n of degree n through the n+1
Chebyshev points x_j = cos(π j / n) is within twice the dropped tail of the series (aliasing:
Trefethen, Approximation Theory and Approximation Practice, ch. 4), so

    |s(τ) - p_n(x)| ≤ Σ|a_i| · 4 Σ_{k>n} (ω_max L / 2)^k / k!      (:func:`tail_bound`)

and the same for the rate with Σ|a_i ω_i| (the rate is itself a sum of sines of the same
frequencies, interpolated from its values at the same points). The degree is the
smallest that makes the bound ≤ 2^-53 (below the rounding of the direct sum itself).

The value at τ depends only on τ: the block index, x and Clenshaw's recurrence are the
same element-wise float operations for a scalar and for an array (additions and
multiplications, rounded the same way by Python floats and numpy), and each block's
coefficients are computed one way only. So one time at a time and a whole table of times
give the same floats, bit for bit.
"""
from __future__ import annotations

import math
import numpy as np

A_BLOCK = 8.0  #: ω_max L of a block: degree 32 for 2^-53, 33 points per block of 16/ω_max s
BLOCK_MAX = 1.0  #: [s] longest block (a sum of slow cosines gets a lower degree instead)
EPS = 2.0 ** -53  #: the bound the degree is chosen for, relative to Σ|a_i| (Σ|a_i ω_i| for the rate)
CACHE_BLOCKS = 64  #: blocks of coefficients kept (a run moves forward in time; older ones are dropped)


def tail_bound(a: float, n: int) -> float:
    """4 Σ_{k>n} (a/2)^k / k!: |s - p_n| / Σ|a_i| on a block with ω_max L = a (module docstring)."""
    term = (a / 2) ** (n + 1) / math.factorial(n + 1)
    total, k = 0.0, n + 1
    while k <= a or term > 1e-20 * total:  # past k = a the terms fall faster than geometrically
        total += term
        k += 1
        term *= (a / 2) / k
    return 4 * total


def degree_for(a: float, eps: float = EPS) -> int:
    """The smallest degree n with :func:`tail_bound` (a, n) ≤ eps."""
    n = 0
    while tail_bound(a, n) > eps:
        n += 1
    return n


class CosineSumBlocks:
    """s(τ) = Σ a_i cos(ω_i τ + φ_i) and ṡ(τ) from blocks of Chebyshev coefficients (module docstring).

    ``block`` is the block length T_b [s] (default: ω_max T_b / 2 = :data:`A_BLOCK`, at most
    :data:`BLOCK_MAX`); the degree follows from it. A block's coefficients come from the sum at
    its n+1 points, by angle addition: cos(ψ_i + θ_ij) with ψ_i = ω_i c_m + φ_i (400 cosines and
    sines per block) and θ_ij = ω_i L x_j the same for every block (computed once).
    """

    def __init__(self, amps, w, phases, block: float | None = None):
        self.a, self.w, self.phi = (np.asarray(v, dtype=float) for v in (amps, w, phases))
        w_max = float(np.max(np.abs(self.w)))
        self.T = float(block) if block is not None else (
            BLOCK_MAX if w_max * BLOCK_MAX / 2 <= A_BLOCK else 2 * A_BLOCK / w_max)
        self.L = self.T / 2  #: half-length of a block [s]
        self.a_block = w_max * self.L  #: ω_max L
        self.n = max(1, degree_for(self.a_block))  #: degree of each block's interpolant
        self.bound = tail_bound(self.a_block, self.n)  #: interpolation error bound / Σ|a_i| (rate: / Σ|a_i ω_i|)
        j = np.arange(self.n + 1)
        self.x_nodes = np.cos(np.pi * j / self.n)  #: Chebyshev points of the second kind, 1 down to -1
        # c_k = (2/n) Σ''_j f_j cos(π j k / n), the end terms (j = 0, n) halved, then c_0 and c_n halved
        M = np.cos(np.pi * np.outer(j, j) / self.n) * (2.0 / self.n)
        M[:, 0] *= 0.5
        M[:, -1] *= 0.5
        M[0] *= 0.5
        M[-1] *= 0.5
        self._M = M
        theta = np.multiply.outer(self.L * self.x_nodes, self.w)  # (n+1, N)
        self._C, self._S = np.cos(theta), np.sin(theta)
        self._aw = self.a * self.w
        self._blocks: dict[int, tuple[tuple[list[float], list[float]], np.ndarray]] = {}

    def node_sums(self, centre: float) -> tuple[np.ndarray, np.ndarray]:
        """(s, ṡ) at the points centre + L x_j: Σ a_i (cos ψ_i cos θ_ij - sin ψ_i sin θ_ij) and its rate."""
        psi = self.w * centre + self.phi
        cp, sp = np.cos(psi), np.sin(psi)
        C, S = self._C, self._S  # row sums by numpy's pairwise summation: no BLAS, one fixed order
        f = (C * (self.a * cp)).sum(axis=1) - (S * (self.a * sp)).sum(axis=1)
        g = -((C * (self._aw * sp)).sum(axis=1) + (S * (self._aw * cp)).sum(axis=1))
        return f, g

    def coefficients(self, m: int) -> tuple[list[float], list[float]]:
        """Block m's Chebyshev coefficients c_0..c_n of s and of ṡ (Python floats), computed once per block."""
        return self._block(m)[0]

    def _block(self, m: int) -> tuple[tuple[list[float], list[float]], np.ndarray]:
        """Block m's coefficients as Python floats and as one (2, n+1) array (rows: s, ṡ), the same values."""
        hit = self._blocks.get(m)
        if hit is not None:
            return hit
        f, g = self.node_sums((m + 0.5) * self.T)
        cf, cg = (self._M * f).sum(axis=1), (self._M * g).sum(axis=1)
        out = ((cf.tolist(), cg.tolist()), np.stack([cf, cg])[:, :, None])
        if len(self._blocks) >= CACHE_BLOCKS:
            self._blocks.clear()
        self._blocks[m] = out
        return out

    def scalar(self, tau: float) -> tuple[float, float]:
        """(s, ṡ) at one time τ, with Python floats (the same operations as :meth:`array`)."""
        q = math.floor(tau / self.T)
        x = (tau - (q + 0.5) * self.T) / self.L
        cf, cg = self.coefficients(q)
        x2 = x + x
        b1 = b2 = 0.0
        d1 = d2 = 0.0
        for k in range(self.n, 0, -1):  # Clenshaw: b_k = c_k + 2x b_{k+1} - b_{k+2}
            b1, b2 = cf[k] + x2 * b1 - b2, b1
            d1, d2 = cg[k] + x2 * d1 - d2, d1
        return cf[0] + x * b1 - b2, cg[0] + x * d1 - d2

    def array(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s, ṡ) at every time of the array τ: element by element the floats of :meth:`scalar`."""
        tau = np.asarray(tau, dtype=float)
        q = np.floor(tau / self.T).ravel()
        x = ((tau - (q.reshape(tau.shape) + 0.5) * self.T) / self.L).ravel()
        v, r = np.empty(len(x)), np.empty(len(x))
        for m in np.unique(q).tolist():  # the times of each block
            sel = q == m
            xm = x[sel]
            c = self._block(int(m))[1]  # s and ṡ side by side: one recurrence on (2, len) rows
            x2 = xm + xm
            b1 = b2 = np.zeros((2, len(xm)))
            for k in range(self.n, 0, -1):  # b_k = c_k + 2x b_{k+1} - b_{k+2}: the scalar's operations and order
                b1, b2 = c[:, k] + x2 * b1 - b2, b1
            out = c[:, 0] + xm * b1 - b2
            v[sel], r[sel] = out[0], out[1]
        return v.reshape(tau.shape), r.reshape(tau.shape)
