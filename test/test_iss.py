"""The ISS certificate (spec Section 7): the dHp/dt identity from the equations of motion, N and P
by independent eigenvalue checks, the bounds against long simulations, and the misprinted (36)."""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, cfg
from tmd_control.core import iss, model
from tmd_control.core.design import make_design
from tmd_control.core.law import ida_pbc_force, make_law
from tmd_control.core.params import config_from_dict, load_yaml
from tmd_plant_sim.disturbances import Profile
from tmd_plant_sim.plant import rhs, simulate_continuous

CUBIC = dict(plant=dict(beta1=100.0, beta2=100.0), design=dict(beta1a=100.0))  # the paper's cubic case


def default_design():
    return make_design(config_from_dict(load_yaml(os.path.join(ROOT, "config", "controller.yaml"))))


# found by a random search: N(ε) > 0 on two separate intervals of ε
TWO_INTERVALS = dict(plant=dict(k2=7.5), design=dict(r1=1.7, r2=3.5e-3, c1a=39.3, c4a=-3.43, k1a=0.25,
                                                     use_recommended=False))
DESIGNS = {"default": default_design, "paper_linear": lambda: make_design(cfg()),
           "paper_cubic": lambda: make_design(cfg(**CUBIC)), "two_intervals": lambda: make_design(cfg(**TWO_INTERVALS))}


def hp_by_hand(d, plant, eps, x, printed=False):
    """Hp (36) written out; ``printed`` uses the paper's misprinted β2a x2⁴."""
    x1, x2, p1, p2 = x
    delta = x2 - x1
    a = d.k1a
    quart = d.beta2a * (x2 ** 4 if printed else delta ** 4)
    return (0.25 * (d.beta1a * x1 ** 4 + quart)
            + 0.5 * (d.k1a * x1 ** 2 + d.k2a * delta ** 2 + (p1 + eps * a * plant.m1 * x1) ** 2 / d.m1a
                     + (p2 + eps * a * plant.m2 * x2) ** 2 / d.m2a))


def grad_hp_by_hand(d, plant, eps, x, printed=False):
    """∂Hp/∂x differentiated by hand."""
    x1, x2, p1, p2 = x
    delta = x2 - x1
    a = d.k1a
    w1 = (p1 + eps * a * plant.m1 * x1) / d.m1a
    w2 = (p2 + eps * a * plant.m2 * x2) / d.m2a
    if printed:
        q1, q2 = d.beta1a * x1 ** 3, d.beta2a * x2 ** 3
    else:
        q1, q2 = d.beta1a * x1 ** 3 - d.beta2a * delta ** 3, d.beta2a * delta ** 3
    return np.array([q1 + d.k1a * x1 - d.k2a * delta + w1 * eps * a * plant.m1,
                     q2 + d.k2a * delta + w2 * eps * a * plant.m2, w1, w2])


def plant_law_rhs(design, x, F, v0):
    """ẋ of the nonlinear plant (tmd_plant_sim.plant.rhs) under the law (28)/(33) on measurements."""
    x1, x2, p1, p2 = x
    v1, v2 = p1 / design.plant.m1 - v0, p2 / design.plant.m2 - v0
    u = ida_pbc_force(x1, x2, v1, v2, design.gains)
    return np.array(rhs(design.plant, x1, x2, p1, p2, u, F, v0))


def random_states(rng, n, scale=(0.05, 0.05, 0.5, 0.01)):
    return rng.normal(size=(n, 4)) * np.array(scale)


@pytest.mark.parametrize("name", list(DESIGNS))
def test_hp_rate_identity_along_plant_and_law(name):
    design = DESIGNS[name]()
    d, plant = design.derived, design.plant
    cert = iss.certificate(plant, d)
    rng = np.random.default_rng(1)
    for eps in (cert.eps, 0.3 * cert.eps_intervals[0][1], 2.0 * cert.eps_intervals[0][1]):
        for x in random_states(rng, 50):
            F, v0 = rng.normal(scale=5.0), rng.normal(scale=0.2)
            grad = grad_hp_by_hand(d, plant, eps, x)
            fx = plant_law_rhs(design, x, F, v0)
            exact = float(grad @ fx)
            scale = float(np.abs(grad) @ np.abs(fx))  # size of the terms that cancel
            assert iss.hp_rate(plant, d, eps, x, F, v0) == pytest.approx(exact, abs=1e-12 * scale)
            assert iss.hp(plant, d, eps, x) == pytest.approx(hp_by_hand(d, plant, eps, x), rel=1e-13)
    # and the hand gradient itself against a central difference
    x = random_states(rng, 1)[0]
    h = 1e-6 * np.array([0.05, 0.05, 0.5, 0.01])
    fd = [(hp_by_hand(d, plant, cert.eps, x + h[i] * np.eye(4)[i])
           - hp_by_hand(d, plant, cert.eps, x - h[i] * np.eye(4)[i])) / (2 * h[i]) for i in range(4)]
    assert grad_hp_by_hand(d, plant, cert.eps, x) == pytest.approx(fd, rel=1e-6, abs=1e-9)


def P_by_hand(design, eps):
    d, plant = design.derived, design.plant
    a = d.k1a
    K = np.array([[d.k1a + d.k2a, -d.k2a], [-d.k2a, d.k2a]])
    T = np.eye(4)
    T[2:, :2] = eps * a * np.diag([plant.m1, plant.m2])  # p + ε k1a M q
    D = np.zeros((4, 4))
    D[:2, :2] = K
    D[2:, 2:] = np.diag([1 / d.m1a, 1 / d.m2a])
    return T.T @ D @ T


def N_by_hand(design, eps):
    """N from the closed loop plant + law (core/model.py), not from the desired system's blocks."""
    Kx, Kv = design.kx()
    A_cl, _, _ = model.closed_loop_matrices(design.plant, Kx, Kv)
    P = P_by_hand(design, eps)
    return -0.5 * (P @ A_cl + A_cl.T @ P)


@pytest.mark.parametrize("name", list(DESIGNS))
def test_N_positive_exactly_inside_the_intervals(name):
    design = DESIGNS[name]()
    cert = iss.certificate(design.plant, design.derived)
    assert cert.exists
    top = max(hi for _, hi in cert.eps_intervals)
    grid = np.concatenate((np.geomspace(top * 1e-8, top * 20, 3000), -np.geomspace(1e-8, 1e3, 50), [0.0]))
    for eps in grid:
        lam = np.linalg.eigvalsh(N_by_hand(design, eps))[0]
        inside = any(lo < eps < hi for lo, hi in cert.eps_intervals)
        near = any(min(abs(eps - lo), abs(eps - hi)) < 1e-6 * top for lo, hi in cert.eps_intervals)
        if not near:
            assert (lam > 0) == inside, (eps, lam)
    for _lo, hi in cert.eps_intervals:  # the sign flips at each reported edge
        assert np.linalg.eigvalsh(N_by_hand(design, hi * (1 - 1e-7)))[0] > 0
        assert np.linalg.eigvalsh(N_by_hand(design, hi * (1 + 1e-7)))[0] < 0


def test_two_intervals_are_both_reported():
    design = DESIGNS["two_intervals"]()
    (a, b), (c, e) = iss.certificate(design.plant, design.derived).eps_intervals
    assert a == 0.0 < b < c < e
    for eps in np.linspace(b, c, 200)[1:-1]:  # the gap
        assert np.linalg.eigvalsh(N_by_hand(design, eps))[0] < 0
    assert np.linalg.eigvalsh(N_by_hand(design, 0.5 * (c + e)))[0] > 0


def test_no_certificate_without_Cd_positive():
    design = make_design(cfg(design=dict(r1=1.0, r2=0.5, c1a=0.5)))  # r2/r1 > c1a/c2 breaks (27)
    assert not any(c.ok for c in design.checks if c.name == "Cd_positive_definite")
    cert = iss.certificate(design.plant, design.derived)
    assert cert.eps_intervals == () and cert.alpha is None and cert.bounds() is None
    for eps in np.geomspace(1e-8, 1e3, 400):
        assert np.linalg.eigvalsh(N_by_hand(design, eps))[0] <= 0
    check, = [c for c in design.checks if c.name == "iss_certificate"]
    assert not check.ok and "N(eps)" in check.detail
    j = design.as_dict()["iss"]
    assert j["eps_intervals"] == [] and all(v is None for k, v in j.items() if k != "eps_intervals")


@pytest.mark.parametrize("name", list(DESIGNS))
def test_P_positive_for_every_eps(name):
    design = DESIGNS[name]()
    for eps in np.concatenate((-np.geomspace(1e-6, 1e2, 40), [0.0], np.geomspace(1e-6, 1e2, 40))):
        P = iss.P_matrix(design.plant, design.derived, eps)
        assert np.allclose(P, P_by_hand(design, eps), rtol=1e-12, atol=1e-12 * np.abs(P).max())
        np.linalg.cholesky(P)  # raises unless P > 0


@pytest.mark.parametrize("name", list(DESIGNS))
def test_alpha_is_the_decay_rate_and_at_most_the_slowest_pole(name):
    design = DESIGNS[name]()
    cert = iss.certificate(design.plant, design.derived)
    P, N = P_by_hand(design, cert.eps), N_by_hand(design, cert.eps)
    assert cert.alpha == pytest.approx(min(np.linalg.eigvals(np.linalg.solve(P, N)).real), rel=1e-8)
    assert cert.alpha <= -max(z.real for z in design.poles) * (1 + 1e-9)
    lo, hi = cert.eps_intervals[0]
    for eps in np.linspace(lo, hi, 50)[1:-1]:  # ε maximises α
        assert float(iss.alpha(design.plant, design.derived, eps)) <= cert.alpha * (1 + 1e-9)


def test_paper_force_gain_is_the_static_gain():
    # the paper's design is overdamped from F to x1: h ≥ 0, so ‖h‖₁ = DC gain = 1/k1a = r1/k1
    design = DESIGNS["paper_linear"]()
    p2p = iss.peak_to_peak_gains(design.plant, design.derived)
    assert p2p["x1"]["F"] == pytest.approx(1.0 / design.derived.k1a, rel=1e-6)
    cert = iss.certificate(design.plant, design.derived)
    for out in ("x1", "delta"):
        for k in ("F", "z0dot"):
            assert cert.bounds()[out][k] >= p2p[out][k]  # a valid bound is never below the exact gain


@pytest.mark.parametrize("name", ["default", "paper_linear"])
def test_peak_to_peak_converged_and_independent_of_the_grid(name):
    design = DESIGNS[name]()
    A, b, dd = iss.desired_matrices(design.plant, design.derived)
    Kx, Kv = design.kx()
    A_cl, b_cl, d_cl = model.closed_loop_matrices(design.plant, Kx, Kv)
    assert np.allclose(A, A_cl, rtol=1e-12, atol=1e-9)  # plant + law is the desired system (14)
    assert np.allclose(dd, d_cl, rtol=1e-12, atol=1e-12)
    pairs = {"x1F": (b, iss.OUTPUTS["x1"]), "dz": (dd, iss.OUTPUTS["delta"])}
    coarse, fine = iss.peak_to_peak(A, pairs), iss.peak_to_peak(A, pairs, n=200_000)
    for k in pairs:
        assert coarse[k] == pytest.approx(fine[k], rel=1e-6)
    # ∫h ≤ ∫|h|, with ∫h the DC gain -C A⁻¹ B
    for k, (B, C) in pairs.items():
        assert abs(C @ np.linalg.solve(A, B)) <= fine[k] * (1 + 1e-9)


class PiecewiseRandom(Profile):
    """Random levels in [-amp, amp] held for ``hold`` s (F), or integrated (floor: rate is the level)."""

    def __init__(self, amp, hold, duration, seed, integrate):
        self.levels = np.random.default_rng(seed).uniform(-amp, amp, int(duration / hold) + 2)
        self.hold, self.integrate = hold, integrate
        self.cum = np.concatenate(([0.0], np.cumsum(self.levels) * hold))

    def jumps(self):
        return [] if self.integrate else ["a held level jumps at every hold"]

    def _i(self, t):
        return min(int(t / self.hold), len(self.levels) - 1)

    def value(self, t):
        i = self._i(t)
        return self.cum[i] + self.levels[i] * (t - i * self.hold) if self.integrate else self.levels[i]

    def rate(self, t):
        return self.levels[self._i(t)] if self.integrate else 0.0


@pytest.mark.parametrize("name,duration,h", [("default", 60.0, 1e-3), ("paper_cubic", 20.0, 2.5e-4)])
def test_long_simulation_stays_inside_the_bounds(name, duration, h):
    design = DESIGNS[name]()
    cert = iss.certificate(design.plant, design.derived)
    F_max, w_max = 20.0, 0.5
    law = make_law(design.control, design.gains)
    force = PiecewiseRandom(F_max, 0.37, duration, 7, integrate=False)
    floor = PiecewiseRandom(w_max, 0.53, duration, 8, integrate=True)
    _, x = simulate_continuous(design.plant, law, duration, h, floor=floor, force=force, Kx=design.kx()[0])
    x1, delta = np.abs(x[:, 0]).max(), np.abs(x[:, 1] - x[:, 0]).max()
    assert x1 > 0 and delta > 0
    assert x1 <= iss.peak_bound(cert, "x1", F_max, w_max)
    assert delta <= iss.peak_bound(cert, "delta", F_max, w_max)
    if cert.c4 is None:  # linear: the exact peak-to-peak gains bound it too, and more tightly
        p2p = iss.peak_to_peak_gains(design.plant, design.derived)
        assert x1 <= p2p["x1"]["F"] * F_max + p2p["x1"]["z0dot"] * w_max
        assert delta <= p2p["delta"]["F"] * F_max + p2p["delta"]["z0dot"] * w_max
        assert iss.peak_bound(cert, "x1", F_max, w_max) == pytest.approx(
            cert.bounds()["x1"]["F"] * F_max + cert.bounds()["x1"]["z0dot"] * w_max)


def test_initial_condition_decays_at_alpha():
    design = DESIGNS["default"]()
    cert = iss.certificate(design.plant, design.derived)
    x0 = np.array([0.05, -0.02, 0.3, 0.001])
    t, x = simulate_continuous(design.plant, make_law(design.control, design.gains), 20.0, 1e-3, x0=x0,
                               Kx=design.kx()[0])
    bound = cert.bounds()["x1"]["x0"] * np.exp(-cert.alpha * t) * np.linalg.norm(x0)
    assert np.all(np.abs(x[:, 0]) <= bound)
    bound_d = cert.bounds()["delta"]["x0"] * np.exp(-cert.alpha * t) * np.linalg.norm(x0)
    assert np.all(np.abs(x[:, 1] - x[:, 0]) <= bound_d)


def test_printed_36_with_beta2a_x2_fails_for_the_cubic_case():
    design = DESIGNS["paper_cubic"]()
    d, plant = design.derived, design.plant
    cert = iss.certificate(plant, d)
    rng = np.random.default_rng(36)
    worst_printed, worst_corrected = -math.inf, -math.inf
    for x in random_states(rng, 4000, scale=(1.0, 1.0, 1.0, 1.0)):
        fx = plant_law_rhs(design, x, 0.0, 0.0)
        worst_printed = max(worst_printed, float(grad_hp_by_hand(d, plant, cert.eps, x, printed=True) @ fx))
        worst_corrected = max(worst_corrected, float(grad_hp_by_hand(d, plant, cert.eps, x) @ fx))
    assert worst_printed > 0  # a state where the printed Hp grows with no disturbance
    assert worst_corrected <= 0


def test_cli_iss_key():
    r = subprocess.run([sys.executable, "-m", "tmd_control.tools.design", "config/paper_k2_3.yaml", "--json",
                        "--points", "20"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)["iss"]
    assert len(j["eps_intervals"]) >= 1 and j["eps_intervals"][0][0] == 0.0
    lo, hi = j["eps_intervals"][0]
    assert lo < j["eps"] < hi and j["alpha"] > 0
    assert set(j["bounds"]) == {"x1", "delta"} == set(j["peak_to_peak"])
    for out in ("x1", "delta"):
        assert set(j["bounds"][out]) >= {"F", "z0dot"}
        assert set(j["peak_to_peak"][out]) == {"F", "z0dot"}
