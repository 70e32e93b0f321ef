"""Plant model and integrators: energy, passivity (Theorems 1, 2), step checks, divergence."""
import numpy as np
import pytest
from scipy.linalg import expm

from conftest import cfg
from tmd_control.core import model
from tmd_control.core.design import make_design
from tmd_control.core.law import make_law
from tmd_plant_sim.disturbances import make_floor, make_profile
from tmd_plant_sim.plant import (DivergenceError, PlantIntegrator, StepSizeError, hamiltonian,
                                 local_jacobian, max_eigen_modulus, rhs, rk4_step, substeps_for, simulate_continuous)
from tmd_plant_sim.rig import simulate


def Hd_spec(p, r1, r2, k1a, beta1a, x):
    """Hd (16)/(31) written from the spec: ¼(β1a x1⁴ + β2a δ⁴) + ½(k1a x1² + k2a δ² + p1²/m1a + p2²/m2a)."""
    x1, x2, p1, p2 = x.T
    d = x2 - x1
    return (0.25 * (beta1a * x1 ** 4 + p["beta2"] / r2 * d ** 4)
            + 0.5 * (k1a * x1 ** 2 + p["k2"] / r2 * d ** 2 + p1 ** 2 / (r1 * p["m1"]) + p2 ** 2 / (r2 * p["m2"])))


@pytest.mark.parametrize("cubic", [False, True])
def test_hd_never_increases_without_disturbance(cubic):
    plant = dict(m1=10.0, m2=0.2, k1=10.0, k2=3.0, c1=10.0, c2=2.0, beta1=0.0, beta2=0.0)
    if cubic:
        plant.update(beta1=200.0, beta2=50.0)
    r1, r2, c1a, b1a = 1.0, 1e-3, 50.0, (150.0 if cubic else 0.0)
    c = cfg(plant=plant, design=dict(r1=r1, r2=r2, c1a=c1a, beta1a=b1a))
    d = make_design(c, check_sampled=False)
    Kx, _ = d.kx()
    t, x = simulate_continuous(c.plant, make_law(c.control, d.gains), 20.0, 5e-4,
                               x0=(0.2, 0.25, -1.0, 0.05), Kx=Kx)
    H = Hd_spec(plant, r1, r2, plant["k1"] / r1, b1a, x)
    dH = np.diff(H)
    assert np.all(dH <= 1e-12 * H[0]), dH.max()
    assert H[-1] < 0.05 * H[0]  # and it really dissipates (GAS)


def test_passive_plant_energy_decreases():
    c = cfg(plant=dict(beta1=100.0, beta2=30.0))
    t, x = simulate_continuous(c.plant, lambda *a: 0.0, 10.0, 1e-3, x0=(0.3, -0.2, 0.5, 0.0))
    H = np.array([hamiltonian(c.plant, *row) for row in x])
    assert np.all(np.diff(H) <= 1e-12 * H[0]) and H[-1] < H[0]


def test_unstable_rk4_step_is_refused():
    d = make_design(cfg())  # the paper's case: fast pole about -2059 rad/s
    Kx, _ = d.kx()
    # RK4 is stable for h|λ| <= 2.785: h = 2 ms gives 4.1
    with pytest.raises(StepSizeError, match=r"h\|λ\| = 4.1\d* > 2.785"):
        simulate_continuous(d.plant, make_law(d.control, d.gains), 0.1, 2e-3, Kx=Kx)
    simulate_continuous(d.plant, make_law(d.control, d.gains), 0.01, 1e-3, Kx=Kx)  # 2.06: accepted


def test_given_substeps_are_checked_and_automatic_ones_chosen():
    stiff = cfg(plant=dict(k2=2e5)).plant  # |λ| ≈ sqrt(k2/m2) ≈ 1000 rad/s
    with pytest.raises(StepSizeError):
        PlantIntegrator(stiff, 0.01, substeps=1)
    auto = PlantIntegrator(stiff, 0.01)
    lam = np.max(np.abs(np.linalg.eigvals(model.plant_matrices(stiff)[0])))
    assert auto.substeps >= lam * 0.01 / 0.5


def test_free_response_equals_matrix_exponential():
    c = cfg()
    A = model.plant_matrices(c.plant)[0]
    x0 = np.array([0.1, -0.05, 0.2, 0.01])
    for integrator in ("rk4", "exact"):
        sim = PlantIntegrator(c.plant, 1e-3, x0=x0, integrator=integrator)
        for _ in range(2000):
            sim.advance(0.0)
        assert np.allclose(sim.state, expm(A * 2.0) @ x0, rtol=1e-8, atol=1e-11)


def test_exact_and_rk4_agree_with_held_force_and_disturbances():
    d = make_design(cfg(design=dict(r2=1e-3, c1a=50.0), control=dict(rate_hz=1000.0)))
    law = make_law(d.control, d.gains)
    floor = make_floor({"type": "noise", "rms": 0.005, "f_max": 3.0, "seed": 3})
    force = make_profile({"type": "pulse", "amplitude": 10.0, "width": 0.2, "t0": 0.5})
    a = simulate(d.plant, law, 1000.0, 3.0, delay_steps=1, floor=floor, force=force, integrator="rk4",
                 substeps=4)
    b = simulate(d.plant, law, 1000.0, 3.0, delay_steps=1, floor=floor, force=force, integrator="exact",
                 substeps=4)
    assert np.max(np.abs(a.z1 - b.z1)) < 1e-3 * np.max(np.abs(a.z1))


def test_zoh_delay_applies_the_force_later():
    d = make_design(cfg(design=dict(r2=1e-3, c1a=50.0), control=dict(rate_hz=1000.0)))
    r = simulate(d.plant, make_law(d.control, d.gains), 1000.0, 0.05, delay_steps=3,
                 x0=(0.01, 0.0, 0.0, 0.0))
    assert np.all(r.u_applied[:3] == 0.0)
    assert np.array_equal(r.u_applied[3:], r.u_cmd[:-3])


def test_unstable_sampled_loop_is_reported_as_divergence():
    d = make_design(cfg(control=dict(rate_hz=1000.0)))  # paper case: unstable at 1 kHz
    assert not d.sampled.stable
    with pytest.raises(DivergenceError, match="diverged at t = "):
        simulate(d.plant, make_law(d.control, d.gains), 1000.0, 5.0, delay_steps=1,
                 x0=(1e-3, 0.0, 0.0, 0.0))


def test_cubic_spring_stiffening_adds_substeps():
    plant = cfg(plant=dict(beta2=1e7)).plant
    sim = PlantIntegrator(plant, 1e-3, x0=(0.0, 0.2, 0.0, 0.0))
    # local k2 + 3 β2 δ² = 3 + 1.2e6: |λ| ≈ sqrt(1.2e6 / 0.2) ≈ 2450 rad/s, h|λ| ≈ 2.45 > 0.5
    assert sim._n_sub() >= 5
    sim.advance(0.0)  # stays finite


@pytest.mark.parametrize("case", ["linear", "cubic", "cubic_stiff", "substeps"])
def test_tabulated_step_equals_the_reference_rk4_bit_for_bit(case):
    # advance() uses tabulated disturbances and RK4 written out; rk4_step of rhs calling the
    # profiles is the reference: the states must be the same floats
    plant = {"linear": {}, "cubic": dict(beta1=200.0, beta2=50.0), "cubic_stiff": dict(beta2=1e8),
             "substeps": {}}[case]
    p = cfg(plant=plant).plant
    floor = make_floor({"type": "noise", "rms": 0.005, "f_max": 5.0, "seed": 3, "components": 50})
    force = make_profile([{"type": "pulse", "amplitude": 20.0, "width": 0.1, "t0": 0.05},
                          {"type": "sine", "amplitude": 1.0, "frequency": 3.0}])
    x0 = (0.01, 0.05 if case == "cubic_stiff" else 0.02, 0.0, 0.0)
    substeps = 3 if case == "substeps" else None
    fast = PlantIntegrator(p, 1e-3, floor, force, x0, substeps)
    fast.table_steps = 37  # blocks that do not divide the run
    ref = PlantIntegrator(p, 1e-3, floor, force, x0, substeps)
    ns = set()
    for k in range(300):
        u = 5.0 * np.sin(0.01 * k)
        x1, x2, p1, p2 = ref.state
        z0, v0 = float(floor.value(ref.t)), float(floor.rate(ref.t))
        assert fast.measure() == (x1, x2, p1 / p.m1 - v0, p2 / p.m2 - v0)
        assert fast.absolute() == (z0, x1 + z0, x2 + z0, v0, p1 / p.m1, p2 / p.m2)
        assert fast.force_now() == float(force.value(ref.t))
        n = ref.substeps if not p.cubic else substeps_for(  # the count from the exact |λ|max
            ref.period, max(max_eigen_modulus(local_jacobian(p, x1, x2)), ref._lam0), substeps, "plant")
        assert fast._n_sub() == n
        h = ref.period / n
        x = ref.state
        for i in range(n):
            ti = ref.t + i * h
            x = rk4_step(lambda t, xi: rhs(p, *xi, u, float(force.value(t)), float(floor.rate(t))), ti, x, h)
        ref.state = x
        ref.k += 1
        assert fast.advance(u) == x
        if not 224 <= k < 266:  # the real-time plant's, after each tick; none while "late" (catch-up)
            fast.prepare()  # this step's block ready, one part of the next one computed
            assert fast._table.k0 <= fast.k < fast._table.k0 + fast._table.steps
        if k == 250:  # the block from step 259, begun by the prepare() calls at steps 222-224, finished when used
            assert fast._next.k0 == 259 and not fast._next.ready
        ns.add(n)
    assert len(ns) > 1 if case == "cubic_stiff" else ns == {3 if case == "substeps" else 1}
