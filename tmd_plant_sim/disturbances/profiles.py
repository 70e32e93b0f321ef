"""Disturbance signals s(t) with their derivative: step, pulse, sums of cosines, chirp (no ROS).

Each profile gives its value and time derivative at any time t (float or array):
``value(t)``, ``rate(t)``, and ``jumps()``: where s(t) is discontinuous (a floor
profile must have none, its start and end included).
"""
from __future__ import annotations

import math

import numpy as np

from tmd_control.core.params import ParameterError

from tmd_plant_sim.disturbances.chebyshev import CosineSumBlocks


class Profile:
    """A signal s(t) with its derivative; subclasses implement both, vectorised over t."""

    def jumps(self) -> list[str]:
        """Where s(t) jumps, one line each (allowed for forces, not for the floor); [] if none."""
        return []

    @property
    def continuous(self) -> bool:
        """True when s(t) is continuous at every time, its start and end included."""
        return not self.jumps()

    def value(self, t):
        raise NotImplementedError

    def rate(self, t):
        raise NotImplementedError

    def table(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(value, rate) at every time of the 1-D array t, equal bit for bit to ``value(t_i)``,
        ``rate(t_i)`` one time at a time (the simulator tabulates whole blocks of steps).

        This default calls the profile once per time; profiles whose formulas are
        element-wise use :meth:`vectorised_table` instead.
        """
        t = np.asarray(t, dtype=float)
        return (np.array([float(self.value(ti)) for ti in t.tolist()], dtype=float),
                np.array([float(self.rate(ti)) for ti in t.tolist()], dtype=float))

    def vectorised_table(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`table` as one array call: exact when value and rate are element-wise formulas."""
        t = np.asarray(t, dtype=float)
        return (np.broadcast_to(np.asarray(self.value(t), dtype=float), t.shape),
                np.broadcast_to(np.asarray(self.rate(t), dtype=float), t.shape))


class Zero(Profile):
    """No disturbance."""

    def value(self, t):
        return np.zeros_like(t, dtype=float) if np.ndim(t) else 0.0

    rate = value
    table = Profile.vectorised_table


class Sum(Profile):
    """The sum of several profiles (a YAML list)."""

    def __init__(self, parts: list[Profile]):
        self.parts = parts

    def jumps(self) -> list[str]:
        return [j for p in self.parts for j in p.jumps()]

    def value(self, t):
        return sum(p.value(t) for p in self.parts)

    def rate(self, t):
        return sum(p.rate(t) for p in self.parts)

    def table(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        parts = [p.table(t) for p in self.parts]  # summed from 0 as value() does, so -0.0 becomes 0.0 alike
        zero = np.zeros(np.shape(t))
        return sum((v for v, _ in parts), zero), sum((r for _, r in parts), zero)


def _smoothstep(t, t0: float, rise: float):
    """0 before t0, 1 after t0 + rise, a half-cosine in between; and its derivative."""
    u = np.clip((np.asarray(t, dtype=float) - t0) / rise, 0.0, 1.0)
    inside = (u > 0) & (u < 1)
    return 0.5 - 0.5 * np.cos(np.pi * u), np.where(inside, 0.5 * np.pi / rise * np.sin(np.pi * u), 0.0)


class Step(Profile):
    """amplitude from t0 on; with rise_time > 0 a half-cosine ramp (continuous)."""

    def __init__(self, amplitude: float, t0: float = 0.0, rise_time: float = 0.0):
        self.a, self.t0, self.rise = amplitude, t0, rise_time

    def jumps(self) -> list[str]:
        if self.rise > 0 or self.a == 0:
            return []
        return [f"a step jumps by {self.a:g} at t = {self.t0:g} s; give it a rise_time > 0"]

    def value(self, t):
        if self.rise > 0:
            return self.a * _out(_smoothstep(t, self.t0, self.rise)[0], t)
        return self.a * _out(np.asarray(t) >= self.t0, t)

    def rate(self, t):
        if self.rise > 0:
            return self.a * _out(_smoothstep(t, self.t0, self.rise)[1], t)
        return _out(np.zeros_like(np.asarray(t, dtype=float)), t)

    table = Profile.vectorised_table  # element-wise formulas


def _out(x, t):
    """Return a float for scalar t, an array otherwise."""
    x = np.asarray(x, dtype=float)
    return x if np.ndim(t) else float(x)


class Pulse(Profile):
    """Pulses of ``amplitude`` and ``width`` from t0, every ``period`` (``count`` of them).

    shape 'rect' (jumps; forces only) or 'half_sine' (continuous). An impulse of area
    J [N s] is a half-sine pulse with amplitude J π / (2 width).
    """

    def __init__(self, amplitude: float, width: float, t0: float = 0.0, period: float = 0.0,
                 count: int = 1, shape: str = "half_sine"):
        self.a, self.w, self.t0, self.period, self.count, self.shape = (
            amplitude, width, t0, period, count, shape)

    def jumps(self) -> list[str]:
        if self.shape == "half_sine" or self.a == 0:
            return []
        return [f"a rect pulse jumps by {self.a:g} at t = {self.t0:g} s; give it shape half_sine"]

    def _phase(self, t):
        t = np.asarray(t, dtype=float) - self.t0
        if self.period > 0:
            k = np.floor(t / self.period)
            ok = (k >= 0) & (k < self.count)
            tau = t - k * self.period
        else:
            ok = np.ones_like(t, dtype=bool)
            tau = t
        return tau, ok & (tau >= 0) & (tau < self.w)

    def value(self, t):
        tau, on = self._phase(t)
        if self.shape == "rect":
            return _out(np.where(on, self.a, 0.0), t)
        return _out(np.where(on, self.a * np.sin(np.pi * tau / self.w), 0.0), t)

    def rate(self, t):
        tau, on = self._phase(t)
        if self.shape == "rect":
            return _out(np.zeros_like(tau), t)
        return _out(np.where(on, self.a * np.pi / self.w * np.cos(np.pi * tau / self.w), 0.0), t)

    table = Profile.vectorised_table  # element-wise formulas


class SumOfCosines(Profile):
    """Σ a_i cos(2π f_i (t - t0) + φ_i) for t ≥ t0 (0 before): sine, multisine, noise, road.

    A sum of many cosines that is band-limited enough is evaluated from piecewise Chebyshev
    interpolants of the sum and its rate (:mod:`.chebyshev`: blocks of fixed absolute time,
    error ≤ :attr:`CosineSumBlocks.bound` · Σ|a_i|, about 2^-53); others, and ``interpolate=False``,
    by the defining formula at every time. Either way the value at t depends on t only.
    """

    CHEB_MIN_COMPONENTS = 16  #: fewer cosines are summed directly (as cheap as the interpolant)
    CHEB_MIN_BLOCK = 0.05  #: [s] shorter blocks (ω_max > 2·8/0.05 rad/s, 51 Hz) are not worth their point sums

    def __init__(self, amps, freqs, phases, t0: float = 0.0, fade_in: float = 0.0,
                 t_end: float = math.inf, fade_out: float = 0.0, interpolate: bool = True):
        self.t_end, self.fade_out = t_end, fade_out  # relative to t0; a half-cosine fade to 0
        self.a = np.asarray(amps, dtype=float)
        self.w = 2 * np.pi * np.asarray(freqs, dtype=float)
        self.phi = np.asarray(phases, dtype=float)
        self.t0, self.fade = t0, fade_in
        self._cache: dict[float, tuple[float, float]] = {}
        #: the piecewise Chebyshev evaluation, or None: the direct sum at every time
        self.blocks: CosineSumBlocks | None = None
        if interpolate and len(self.a) >= self.CHEB_MIN_COMPONENTS:
            blocks = CosineSumBlocks(self.a, self.w, self.phi)
            if blocks.T >= self.CHEB_MIN_BLOCK:
                self.blocks = blocks

    def direct(self) -> "SumOfCosines":
        """The same sum evaluated by its defining formula at every time (a benchmark's baseline)."""
        return SumOfCosines(self.a, self.w / (2 * np.pi), self.phi, self.t0, self.fade, self.t_end,
                            self.fade_out, interpolate=False)

    def jumps(self) -> list[str]:
        """A sum nonzero at its start (no fade_in) or at its end (no fade_out) jumps there."""
        tol = 1e-9 * float(np.sum(np.abs(self.a)))
        out = []
        if self.fade <= 0:
            v = float(self._raw(self.t0)[0])
            if abs(v) > tol:
                out.append(f"starts at t = {self.t0:g} s by jumping from 0 to {v:.4g}; give fade_in > 0")
        if math.isfinite(self.t_end) and self.fade_out <= 0:
            v = float(self._raw(self.t0 + self.t_end)[0])
            if abs(v) > tol:
                out.append(f"ends at t = {self.t0 + self.t_end:g} s by jumping from {v:.4g} to 0; "
                           f"give fade_out > 0")
        return out

    def _raw(self, t):
        tau = np.asarray(t, dtype=float) - self.t0
        arg = np.multiply.outer(tau, self.w) + self.phi
        return np.cos(arg) @ self.a, -(np.sin(arg) @ (self.a * self.w)), tau

    def _direct(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Σ a_i cos(ω_i τ + φ_i), -Σ a_i ω_i sin(ω_i τ + φ_i)) at each τ of a 1-D array, one dot product per time."""
        v, dv = np.empty(len(tau)), np.empty(len(tau))
        aw = self.a * self.w
        for start in range(0, len(tau), self.TABLE_ROWS):
            arg = np.multiply.outer(tau[start:start + self.TABLE_ROWS], self.w) + self.phi
            c, s = np.cos(arg), np.sin(arg)
            a = self.a
            for i in range(len(arg)):
                v[start + i] = c[i] @ a
                dv[start + i] = -(s[i] @ aw)
        return v, dv

    def _support(self, tau):
        """True where the envelope can be nonzero: 0 ≤ τ < t_end."""
        return (tau >= 0) & (tau < self.t_end)

    def _interpolated(self, t):
        """(s, ṡ, τ) from the Chebyshev blocks: exactly 0 outside 0 ≤ τ < t_end (the envelope's support)."""
        if np.ndim(t) == 0:
            tau = t - self.t0
            v, dv = self.blocks.scalar(tau) if self._support(tau) else (0.0, 0.0)
            return v, dv, tau
        tau = np.asarray(t, dtype=float) - self.t0
        v, dv = np.zeros(tau.shape), np.zeros(tau.shape)
        on = self._support(tau)
        v[on], dv[on] = self.blocks.array(tau[on])
        return v, dv, tau

    def _both(self, t):
        """(value, rate) at t; scalar times are cached (RK4 asks for each time several times)."""
        if np.ndim(t) == 0:
            hit = self._cache.get(t)
            if hit is not None:
                return hit
        v, dv, tau = self._raw(t) if self.blocks is None else self._interpolated(t)
        env, denv = self._envelope(tau)
        out = (_out(v * env, t), _out(dv * env + v * denv, t))
        if np.ndim(t) == 0:
            if len(self._cache) > 8:
                self._cache.clear()
            self._cache[t] = out
        return out

    def value(self, t):
        return self._both(t)[0]

    def rate(self, t):
        return self._both(t)[1]

    TABLE_ROWS = 1024  #: times per cosine matrix in :meth:`table` (bounds its memory)

    def table(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """As the scalar formula: the interpolants element-wise, or one dot product per time (a
        matrix product would sum in another order)."""
        t = np.asarray(t, dtype=float)
        if self.blocks is None:
            v, dv = self._direct(t - self.t0)
        else:
            v, dv, _ = self._interpolated(t)
        env, denv = self._envelope(t - self.t0)
        return v * env, dv * env + v * denv

    def _envelope(self, tau):
        if self.fade > 0:
            env, denv = _smoothstep(tau, 0.0, self.fade)
        else:
            env = np.asarray(tau >= 0, dtype=float)
            denv = np.zeros_like(env)
        if math.isfinite(self.t_end):
            if self.fade_out > 0:
                off, doff = _smoothstep(tau, self.t_end - self.fade_out, self.fade_out)
            else:
                off, doff = np.asarray(tau >= self.t_end, dtype=float), np.zeros_like(env)
            env, denv = env * (1 - off), denv * (1 - off) - env * doff
        return env, denv


class Chirp(Profile):
    """Logarithmic sweep A sin φ(t), f from f0 to f1 over ``duration`` from t0 (0 outside)."""

    def __init__(self, amplitude: float, f0: float, f1: float, duration: float, t0: float = 0.0):
        self.a, self.f0, self.f1, self.T, self.t0 = amplitude, f0, f1, duration, t0
        self.L = math.log(f1 / f0)

    def jumps(self) -> list[str]:
        """A chirp starts at sin 0 = 0 but ends at A sin φ(T), in general not 0."""
        v = float(self.value(self.t0 + self.T))
        if abs(v) > 1e-9 * abs(self.a):
            return [f"a chirp ends at t = {self.t0 + self.T:g} s by jumping from {v:.4g} to 0; use it as a "
                    f"force, or a multisine/noise with duration and fade_out > 0 for the floor"]
        return []

    def _phase(self, t):
        tau = np.asarray(t, dtype=float) - self.t0
        on = (tau >= 0) & (tau <= self.T)
        tau_c = np.clip(tau, 0.0, self.T)
        k = np.exp(self.L * tau_c / self.T)
        if self.L == 0:
            return 2 * np.pi * self.f0 * tau_c, 2 * np.pi * self.f0 * np.ones_like(tau_c), on
        return 2 * np.pi * self.f0 * self.T / self.L * (k - 1.0), 2 * np.pi * self.f0 * k, on

    def value(self, t):
        ph, _, on = self._phase(t)
        return _out(np.where(on, self.a * np.sin(ph), 0.0), t)

    def rate(self, t):
        ph, dph, on = self._phase(t)
        return _out(np.where(on, self.a * np.cos(ph) * dph, 0.0), t)

    table = Profile.vectorised_table  # element-wise formulas


ISO_CLASSES = "ABCDEFGH"


def iso8608_gd0(road_class: str) -> float:
    """Class mean Gd(n0) = 16·4^(i-1)·1e-6 m³ at n0 = 0.1 cycles/m (ISO 8608, i = 1..8 for A..H)."""
    if road_class not in ISO_CLASSES or len(road_class) != 1:
        raise ParameterError(f"disturbance 'iso8608': road_class = {road_class!r}; expected one of A..H")
    return 16.0 * 4.0 ** ISO_CLASSES.index(road_class) * 1e-6
