"""N closed loops of the simulated rig at once, vectorised over lanes with numpy (no ROS).

Each lane is the loop :func:`tmd_plant_sim.rig.run_lockstep` runs on a
:class:`tmd_plant_sim.rig.Rig`, with its own plant parameters, IDA-PBC gains (28)/(33),
disturbance realisation and sensor-noise seed; sensor and actuator models and the rate are
shared. Per step k (t_k = k Ts), on every lane:

  1. sensor: (x1, x2, ẋ1, ẋ2) of step max(0, k - sensor delay), + seeded noise, quantised;
  2. law: u = β_δ δ³ + β_x1 x1³ + k_δ δ + k_x1 x1 + c_δ δ̇ + c_x1 ẋ1, saturated at force_limit;
  3. actuator: u of step k - actuator delay, first-order lag, saturated at the actuator limit;
  4. plant: RK4 over the period with that force held (ZOH), the same sub-steps as the scalar
     :class:`tmd_plant_sim.plant.PlantIntegrator` (cubic springs: chosen from the local Jacobian).

The arithmetic is written in the scalar code's order, so a lane equals the scalar loop to
rounding (test/test_batch.py). Only the Rig's default integrator, RK4, is mirrored (not 'exact').
Disturbances are sampled once per realisation on the RK4
stage times and shared by every lane that uses that realisation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from tmd_control.core import model
from tmd_control.core.law import Gains
from tmd_control.core.params import PlantParams

from tmd_plant_sim.disturbances import Profile, Zero
from tmd_plant_sim.plant import (RK4_ACCURACY, STATE_LIMIT, DivergenceError, PlantIntegrator, StepSizeError,
                                 max_eigen_modulus, local_jacobian, substeps_for)
from tmd_plant_sim.rig import ActuatorModel, SensorModel

OK, DIVERGED, STEP_REFUSED = 0, 1, 2  #: lane status codes
SAMPLE_CHUNK = 2048  #: disturbance sample times per profile call (bounds the memory of a sum of cosines)


@dataclass
class BatchResult:
    """Per-lane outcome of :func:`simulate_batch` (metrics over steps >= ``metrics_from``)."""

    status: np.ndarray  #: (N,) OK, DIVERGED or STEP_REFUSED
    failed_step: np.ndarray  #: (N,) step at which the lane failed, -1 if it did not
    z1_rms: np.ndarray  #: (N,) RMS of the absolute main-mass displacement z1 [m]
    u_rms: np.ndarray  #: (N,) RMS of the force applied [N]
    u_peak: np.ndarray  #: (N,) peak |force applied| [N]
    stroke_peak: np.ndarray  #: (N,) peak |δ| = |x2 - x1| [m]
    t: np.ndarray | None = None  #: (steps,) sample times, when recorded
    z1: np.ndarray | None = None  #: (N, steps) as RigRun.z1
    x1: np.ndarray | None = None
    x2: np.ndarray | None = None
    u: np.ndarray | None = None  #: (N, steps) the law's force after its saturation
    u_applied: np.ndarray | None = None  #: (N, steps) the force the actuator applied


def _lane_array(values, n: int, name: str) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name}: expected {n} values (one per lane), got shape {a.shape}")
    return a


def _sample(profile: Profile, times: np.ndarray, what: str) -> np.ndarray:
    """profile.value or .rate at every time of ``times`` (any shape), in chunks."""
    flat = times.reshape(-1)
    out = np.empty_like(flat)
    f = profile.value if what == "value" else profile.rate
    for i in range(0, flat.size, SAMPLE_CHUNK):
        out[i:i + SAMPLE_CHUNK] = f(flat[i:i + SAMPLE_CHUNK])
    return out.reshape(times.shape)


def _stage_times(period: float, n_sub: int, steps: int) -> tuple[np.ndarray, ...]:
    """(t_k, RK4 stage times a, b, c of each sub-step), computed as PlantIntegrator does."""
    tk = np.arange(steps) * period  # Rig.t = k * period
    h = period / n_sub
    ti = tk[:, None] + np.arange(n_sub)[None, :] * h  # self.t + i * h
    return tk, ti, ti + 0.5 * h, ti + h


def _rhs(m1, m2, k1, k2, c1, c2, b1, b2, x1, x2, p1, p2, u, F, v0, cubic: bool):
    """Plant derivative (9)-(13) with cubic springs (30), in tmd_plant_sim.plant.rhs's order."""
    v1 = p1 / m1 - v0
    v2 = p2 / m2 - v0
    d = x2 - x1
    if cubic:
        s2 = k2 * d + b2 * d * d * d + c2 * (v2 - v1)
        dp1 = -k1 * x1 - b1 * x1 * x1 * x1 - c1 * v1 + s2 + u + F
    else:  # β = 0 adds exact zeros only: the same numbers with fewer operations
        s2 = k2 * d + c2 * (v2 - v1)
        dp1 = -k1 * x1 - c1 * v1 + s2 + u + F
    return v1, v2, dp1, -s2


def _norm_bound(P: dict, x1, x2) -> np.ndarray:
    """An upper bound on |λ|max of the local Jacobian: min of its ∞- and 1-norms."""
    d = x2 - x1
    k1l = P["k1"] + 3 * P["b1"] * x1 * x1
    k2l = P["k2"] + 3 * P["b2"] * d * d
    m1, m2, c1, c2 = P["m1"], P["m2"], P["c1"], P["c2"]
    rows = np.maximum.reduce([1 / m1, 1 / m2, k1l + 2 * k2l + (c1 + c2) / m1 + c2 / m2,
                              2 * k2l + c2 / m1 + c2 / m2])
    cols = np.maximum.reduce([k1l + 2 * k2l, 2 * k2l, (1 + c1 + 2 * c2) / m1, (1 + 2 * c2) / m2])
    return np.minimum(rows, cols) * (1 + 1e-9)


def simulate_batch(plants: Sequence[PlantParams], gains: Sequence[Gains], rate_hz: float, steps: int, *,
                   floors: Sequence[Profile] | None = None, forces: Sequence[Profile] | None = None,
                   realisation: Sequence[int] | None = None, seeds: Sequence[int] | int = 0,
                   sensor: SensorModel = SensorModel(), actuator: ActuatorModel = ActuatorModel(),
                   force_limit: float = math.inf, x0=(0.0, 0.0, 0.0, 0.0), substeps: int | None = None,
                   record: bool = False, metrics_from: int = 0,
                   progress: Callable[[float], None] | None = None) -> BatchResult:
    """Run N = len(plants) lockstep loops for ``steps`` periods; lane i uses plants[i], gains[i],
    floors/forces[realisation[i]] (default: realisation i) and sensor-noise seed seeds[i].

    A lane whose state diverges (non-finite or > STATE_LIMIT) or whose cubic springs need a
    fixed ``substeps`` the scalar integrator would refuse is stopped and flagged in ``status``;
    the others go on. ``record`` keeps the (N, steps) trajectories of run_lockstep's RigRun.
    """
    N = len(plants)
    if len(gains) != N:
        raise ValueError(f"gains: {len(gains)} given for {N} plants; give one Gains per lane")
    floors = list(floors) if floors is not None else [Zero()]
    forces = list(forces) if forces is not None else [Zero()] * len(floors)
    if len(forces) != len(floors):
        raise ValueError(f"floors ({len(floors)}) and forces ({len(forces)}) must pair up per realisation")
    R = len(floors)
    ridx = np.arange(N) if realisation is None else np.asarray(realisation, dtype=int)
    if ridx.shape != (N,) or (N and (ridx.min() < 0 or ridx.max() >= R)):
        raise ValueError(f"realisation: expected {N} indices in 0..{R - 1}")
    seeds = np.broadcast_to(np.asarray(seeds, dtype=np.int64), (N,))
    period = 1.0 / rate_hz
    lam0 = np.array([max_eigen_modulus(model.plant_matrices(p)[0]) for p in plants])
    n_base = np.array([substeps_for(period, lam, substeps, "open-loop plant") for lam in lam0])
    out = _empty_result(N, steps, record, period)
    for n_sub in np.unique(n_base):  # lanes with the same sub-steps share the disturbance samples
        lanes = np.flatnonzero(n_base == n_sub)
        _run_group(out, lanes, [plants[i] for i in lanes], [gains[i] for i in lanes], lam0[lanes],
                   int(n_sub), period, steps, floors, forces, ridx[lanes], seeds[lanes], sensor, actuator,
                   force_limit, x0, substeps, record, metrics_from, progress)
    return out


def _empty_result(N: int, steps: int, record: bool, period: float) -> BatchResult:
    nan = np.full(N, np.nan)
    r = BatchResult(np.zeros(N, dtype=int), np.full(N, -1), nan.copy(), nan.copy(), nan.copy(), nan.copy())
    if record:
        r.t = np.arange(steps) * period
        r.z1, r.x1, r.x2, r.u, r.u_applied = (np.full((N, steps), np.nan) for _ in range(5))
    return r


class _Noise:
    """Each lane's sensor noise, drawn from its own default_rng(seed) in Rig.sample's order."""

    CHUNK = 512  #: steps drawn per refill

    def __init__(self, sensor: SensorModel, seeds: np.ndarray):
        self.sp, self.sv = sensor.noise_position, sensor.noise_velocity
        self.per_step = 2 * (self.sp > 0) + 2 * (self.sv > 0)
        self.rngs = [np.random.default_rng(int(s)) for s in seeds] if self.per_step else []
        self.buf, self.pos = None, self.CHUNK

    def next(self) -> list[np.ndarray]:
        """The (per_step, N) draws of this step, in Rig.sample's call order of rng.normal(0, σ)."""
        if self.pos == self.CHUNK:
            scales = ([self.sp] * 2 if self.sp > 0 else []) + ([self.sv] * 2 if self.sv > 0 else [])
            sc = np.tile(scales, self.CHUNK)
            # σ·z equals rng.normal(0, σ) draw for draw (loc + scale·z), at less cost per call
            self.buf = np.stack([r.standard_normal(sc.size) * sc for r in self.rngs], axis=-1).reshape(
                self.CHUNK, self.per_step, len(self.rngs))
            self.pos = 0
        self.pos += 1
        return self.buf[self.pos - 1]


def _quantise(v: np.ndarray, q: float) -> np.ndarray:
    return q * np.round(v / q) if q > 0 else v


def _run_group(out: BatchResult, lanes, plants, gains, lam0, n_sub, period, steps, floors, forces,
               ridx, seeds, sensor, actuator, force_limit, x0, substeps, record, metrics_from, progress):
    n = len(lanes)
    P = {k: np.array([getattr(p, k) for p in plants]) for k in ("m1", "m2", "k1", "k2", "c1", "c2")}
    P["b1"] = np.array([p.beta1 for p in plants])
    P["b2"] = np.array([p.beta2 for p in plants])
    cubic = bool(np.any(P["b1"] > 0) or np.any(P["b2"] > 0))
    G = {k: np.array([getattr(g, k) for g in gains]) for k in
         ("beta_delta", "beta_x1", "k_delta", "k_x1", "c_delta", "c_x1")}
    gain_cubic = bool(np.any(G["beta_delta"] != 0) or np.any(G["beta_x1"] != 0))
    m1, m2, k1, k2, c1, c2, b1, b2 = (P[k] for k in ("m1", "m2", "k1", "k2", "c1", "c2", "b1", "b2"))
    # disturbances on the stage times, laid out (step, sub-step, realisation) and gathered per lane
    used = np.unique(ridx)
    local = np.searchsorted(used, ridx)
    tk, ta, tb, tc = _stage_times(period, n_sub, steps)
    one = len(used) == 1

    def table(profiles, times, what):
        arr = np.stack([_sample(profiles[r], times, what) for r in used], axis=-1)
        return arr[..., 0] if one else arr
    z0_k = table(floors, tk, "value")
    v0_k = table(floors, tk, "rate")
    v0a, v0b, v0c = (table(floors, t, "rate") for t in (ta, tb, tc))
    Fa, Fb, Fc = (table(forces, t, "value") for t in (ta, tb, tc))

    def at(arr, *index):
        v = arr[index]
        return v if one else v[local]
    x1 = np.full(n, float(x0[0]))
    x2 = np.full(n, float(x0[1]))
    p1 = np.full(n, float(x0[2]))
    p2 = np.full(n, float(x0[3]))
    Ds, Da = sensor.delay_steps, actuator.delay_steps
    meas = np.zeros((Ds + 1, 4, n))
    cmd = np.zeros((Da + 1, n))
    u_app = np.zeros(n)
    tau = actuator.time_constant
    alpha = 1.0 - math.exp(-period / tau) if tau > 0 else 1.0
    a_lim = actuator.force_limit
    noise = _Noise(sensor, seeds)
    alive = np.ones(n, dtype=bool)
    status = np.zeros(n, dtype=int)
    failed = np.full(n, -1)
    s_z1 = np.zeros(n)
    s_u = np.zeros(n)
    pk_u = np.zeros(n)
    pk_d = np.zeros(n)
    h = period / n_sub
    thresh = n_sub * RK4_ACCURACY / h  # |λ| up to this keeps n_sub sub-steps (automatic choice)
    scalar_lanes: dict[int, PlantIntegrator] = {}
    rec = (out.z1, out.x1, out.x2, out.u, out.u_applied) if record else None
    every = max(1, steps // 50)
    for k in range(steps):
        # 1. sensors (Rig.sample): the measurement of step max(0, k - Ds)
        v0 = at(v0_k, k)
        slot = meas[k % (Ds + 1)]
        slot[0], slot[1] = x1, x2
        slot[2] = p1 / m1 - v0
        slot[3] = p2 / m2 - v0
        s1, s2_, s3, s4 = meas[max(0, k - Ds) % (Ds + 1)]
        if noise.per_step:
            e = noise.next()
            j = 0
            if noise.sp > 0:
                s1, s2_, j = s1 + e[0], s2_ + e[1], 2
            if noise.sv > 0:
                s3, s4 = s3 + e[j], s4 + e[j + 1]
        s1, s2_ = _quantise(s1, sensor.quantization_position), _quantise(s2_, sensor.quantization_position)
        s3, s4 = _quantise(s3, sensor.quantization_velocity), _quantise(s4, sensor.quantization_velocity)
        # truth at t_k
        z1 = x1 + at(z0_k, k)
        # 2. law (28)/(33) and its saturation
        d = s2_ - s1
        dv = s4 - s3
        if gain_cubic:
            u = (G["beta_delta"] * d * d * d + G["beta_x1"] * s1 * s1 * s1 + G["k_delta"] * d
                 + G["k_x1"] * s1 + G["c_delta"] * dv + G["c_x1"] * s3)
        else:  # zero cubic gains add exact zeros only
            u = G["k_delta"] * d + G["k_x1"] * s1 + G["c_delta"] * dv + G["c_x1"] * s3
        u = np.clip(u, -force_limit, force_limit)  # law.saturate: clamp, and a NaN becomes 0
        u[u != u] = 0.0
        # 3. actuator (Rig.advance): delay, lag, saturation
        cmd[k % (Da + 1)] = u
        ud = cmd[(k - Da) % (Da + 1)] if k >= Da else 0.0
        u_app = u_app + alpha * (ud - u_app)
        u_app = np.clip(u_app, -a_lim, a_lim)
        u_app[u_app != u_app] = 0.0
        if rec is not None:
            for arr, v in zip(rec, (z1, x1, x2, u, u_app)):
                arr[lanes, k] = np.where(alive, v, np.nan)
        if k >= metrics_from:
            s_z1 += z1 * z1
            s_u += u_app * u_app
            np.maximum(pk_u, np.abs(u_app), out=pk_u)
            np.maximum(pk_d, np.abs(x2 - x1), out=pk_d)
        # 4. plant: n_sub RK4 sub-steps with u_app held (exceptional cubic lanes: the scalar code)
        odd = np.zeros(0, dtype=int)
        if cubic:
            odd = np.flatnonzero(alive & (_norm_bound(P, x1, x2) > thresh))
            if odd.size:
                odd = _needs_other_substeps(odd, plants, x1, x2, lam0, period, n_sub, substeps)
                bad = odd[odd < 0]
                if bad.size:  # a fixed sub-step count the scalar integrator refuses
                    bad = -bad - 1
                    status[bad], failed[bad], alive[bad] = STEP_REFUSED, k, False
                odd = odd[odd >= 0]
        before = [(x1[j], x2[j], p1[j], p2[j]) for j in odd]
        for i in range(n_sub):
            v0s, v0m, v0e = at(v0a, k, i), at(v0b, k, i), at(v0c, k, i)
            Fs, Fm, Fe = at(Fa, k, i), at(Fb, k, i), at(Fc, k, i)
            q1 = _rhs(m1, m2, k1, k2, c1, c2, b1, b2, x1, x2, p1, p2, u_app, Fs, v0s, cubic)
            hh = 0.5 * h
            q2 = _rhs(m1, m2, k1, k2, c1, c2, b1, b2, x1 + hh * q1[0], x2 + hh * q1[1], p1 + hh * q1[2],
                      p2 + hh * q1[3], u_app, Fm, v0m, cubic)
            q3 = _rhs(m1, m2, k1, k2, c1, c2, b1, b2, x1 + hh * q2[0], x2 + hh * q2[1], p1 + hh * q2[2],
                      p2 + hh * q2[3], u_app, Fm, v0m, cubic)
            q4 = _rhs(m1, m2, k1, k2, c1, c2, b1, b2, x1 + h * q3[0], x2 + h * q3[1], p1 + h * q3[2],
                      p2 + h * q3[3], u_app, Fe, v0e, cubic)
            w = h / 6.0
            nx1 = x1 + w * (q1[0] + 2 * q2[0] + 2 * q3[0] + q4[0])
            nx2 = x2 + w * (q1[1] + 2 * q2[1] + 2 * q3[1] + q4[1])
            np1 = p1 + w * (q1[2] + 2 * q2[2] + 2 * q3[2] + q4[2])
            np2 = p2 + w * (q1[3] + 2 * q2[3] + 2 * q3[3] + q4[3])
            x1, x2, p1, p2 = nx1, nx2, np1, np2
        for j, state in zip(odd, before):  # springs stiffened past n_sub: integrate as the scalar code
            sim = scalar_lanes.get(j)
            if sim is None:
                r = ridx[j]
                sim = scalar_lanes[j] = PlantIntegrator(plants[j], period, floors[r], forces[r],
                                                        substeps=substeps)
            sim.state = tuple(float(v) for v in state)
            sim.k = k  # the integrator owns the clock: t = t0 + k·period
            try:
                x1[j], x2[j], p1[j], p2[j] = sim.advance(float(u_app[j]))
            except StepSizeError:
                status[j], failed[j], alive[j] = STEP_REFUSED, k, False
            except DivergenceError:
                status[j], failed[j], alive[j] = DIVERGED, k, False
        finite = (np.abs(x1) < STATE_LIMIT) & (np.abs(x2) < STATE_LIMIT) & (np.abs(p1) < STATE_LIMIT) & (
            np.abs(p2) < STATE_LIMIT)
        gone = alive & ~finite
        if gone.any():
            status[gone], failed[gone], alive[gone] = DIVERGED, k, False
        if not alive.all():  # keep dead lanes at rest so they cannot overflow
            x1, x2, p1, p2 = (np.where(alive, v, 0.0) for v in (x1, x2, p1, p2))
            u_app = np.where(alive, u_app, 0.0)
        if progress and k % every == 0:
            progress(k / steps)
    m = max(1, steps - metrics_from)
    out.status[lanes], out.failed_step[lanes] = status, failed
    out.z1_rms[lanes] = np.where(alive, np.sqrt(s_z1 / m), np.nan)
    out.u_rms[lanes] = np.where(alive, np.sqrt(s_u / m), np.nan)
    out.u_peak[lanes] = np.where(alive, pk_u, np.nan)
    out.stroke_peak[lanes] = np.where(alive, pk_d, np.nan)


def _needs_other_substeps(cand, plants, x1, x2, lam0, period, n_sub, substeps) -> np.ndarray:
    """Of the lanes whose norm bound was inconclusive, those whose exact local |λ| changes the
    sub-step count (index j), or for which a fixed count is refused (encoded -j - 1)."""
    keep = []
    for j in cand:
        lam = max_eigen_modulus(local_jacobian(plants[j], float(x1[j]), float(x2[j])))
        try:
            n = substeps_for(period, max(lam, lam0[j]), substeps, "plant (local)")
        except StepSizeError:
            keep.append(-j - 1)
            continue
        if n != n_sub:
            keep.append(j)
    return np.array(keep, dtype=int)
