"""The control law: its formula, saturation, cost-free shape, and model matching (Theorem 1, 2)."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from conftest import cfg
from tmd_control.core.design import make_design
from tmd_control.core.law import ida_pbc_force, make_law, saturate
from tmd_plant_sim.disturbances import make_floor, make_profile
from tmd_plant_sim.plant import simulate_continuous


def test_law_equals_printed_formula_28_33():
    c = cfg(plant=dict(beta1=40.0, beta2=9.0), design=dict(r1=2.0, r2=0.01, c1a=30.0, beta1a=25.0))
    g = make_design(c, check_sampled=False).gains
    x1, x2, v1, v2 = 0.013, -0.021, 0.4, -0.7
    r1, r2, k1, k2, c1, c2, b1, b2, c1a, b1a = 2.0, 0.01, 10, 3, 10, 2, 40, 9, 30, 25
    c4a, k1a = -c2 * r1, k1 / r1
    d = x2 - x1
    u = (b2 * (r1 / r2 - 1) * d ** 3 - (r1 * b1a - b1) * x1 ** 3 + k2 * (r1 / r2 - 1) * d
         + (k1 - r1 * k1a) * x1 + ((1 - r1 / r2) * c2 - 2 * c4a / r2) * (v2 - v1) + (c1 - c1a) * v1)
    assert ida_pbc_force(x1, x2, v1, v2, g) == pytest.approx(u, rel=1e-13)


def test_saturation_and_non_finite():
    assert saturate(150.0, 100.0) == (100.0, True)
    assert saturate(-150.0, 100.0) == (-100.0, True)
    assert saturate(42.0, 100.0) == (42.0, False)
    assert saturate(math.inf, 100.0) == (100.0, True)
    assert saturate(math.nan, 100.0) == (0.0, True)


def test_baselines():
    c = cfg(control=dict(law="pd", kp=5.0, kd=2.0))
    law = make_law(c.control, make_design(c, check_sampled=False).gains)
    assert law(0.0, 0.1, 0.3, -0.2, 0.5, 9.0) == pytest.approx(-5 * 0.1 - 2 * -0.2)
    c = cfg(control=dict(law="skyhook", c_sky=30.0))
    assert make_law(c.control, None)(0.0, 0.1, 0.3, -0.2, 0.5, 0.25) == pytest.approx(-7.5)
    c = cfg(control=dict(law="passive"))
    assert make_law(c.control, None)(0, 1, 2, 3, 4, 5) == 0.0


def desired_rhs_from_spec(plant, r1, r2, c1a, k1a, beta1a, c4a):
    """The desired system (14)-(16), (31) built from the spec's matrices, independently of the code."""
    m1, m2, k2, c2, b2 = plant["m1"], plant["m2"], plant["k2"], plant["c2"], plant.get("beta2", 0.0)
    m1a, m2a, k2a, b2a = r1 * m1, r2 * m2, k2 / r2, b2 / r2
    c2a = r2 * c2 - c4a
    c3a = (r1 - 1) * c1a - (r1 - r2) ** 2 * c2 / r2 - (2 * r1 / r2 - 1) * c4a
    jf = -c4a - (r1 - r2) * c2
    Jd = np.zeros((4, 4))
    Jd[0, 2], Jd[1, 3] = r1, r2  # M^-1 Md
    Jd[2, 0], Jd[3, 1] = -r1, -r2  # -Md M^-1
    Jd[2, 3], Jd[3, 2] = jf, -jf
    Rd = np.zeros((4, 4))
    Rd[2:, 2:] = [[c1a + c2a + c3a, -c2a], [-c2a, c2a + c4a]]
    b = np.array([0, 0, 1.0, 0])
    dd = np.array([-1, -1, c1a, 0.0])

    def f(t, x, F, v0):
        x1, x2, p1, p2 = x
        d = x2 - x1
        grad = np.array([beta1a * x1 ** 3 - b2a * d ** 3 + k1a * x1 - k2a * d,
                         b2a * d ** 3 + k2a * d, p1 / m1a, p2 / m2a])
        return (Jd - Rd) @ grad + b * F(t) + dd * v0(t)
    return f


@pytest.mark.parametrize("cubic", [False, True])
def test_feedback_turns_plant_into_desired_system(cubic):
    """Theorem 1 / 2: plant (11) + law (28)/(33) == desired system (14), same disturbances."""
    plant = dict(m1=10.0, m2=0.2, k1=10.0, k2=3.0, c1=10.0, c2=2.0)
    if cubic:
        plant.update(beta1=50.0, beta2=20.0)
    r1, r2, c1a, beta1a = 2.0, 0.01, 30.0, (80.0 if cubic else 0.0)
    c = cfg(plant=plant, design=dict(r1=r1, r2=r2, c1a=c1a, beta1a=beta1a))
    design = make_design(c, check_sampled=False)
    assert design.valid
    law = make_law(c.control, design.gains)
    floor = make_floor({"type": "sine", "amplitude": 0.05, "frequency": 0.7})
    force = make_profile({"type": "chirp", "amplitude": 5.0, "f0": 0.2, "f1": 5.0, "duration": 4.0})
    x0 = (0.05, -0.02, 0.3, 0.01)
    Kx, _ = design.kx()
    t, x = simulate_continuous(c.plant, law, 4.0, 2e-4, floor=floor, force=force, x0=x0, Kx=Kx)
    f = desired_rhs_from_spec(plant, r1, r2, c1a, plant["k1"] / r1, beta1a, -plant["c2"] * r1)
    ref = solve_ivp(f, (0, 4.0), x0, t_eval=t[::500], args=(force.value, floor.rate),
                    method="DOP853", rtol=1e-11, atol=1e-13)
    scale = np.max(np.abs(ref.y), axis=1)
    err = np.max(np.abs(x[::500].T - ref.y), axis=1) / scale
    assert np.all(err < 1e-7), err


def test_plant_without_matching_law_is_not_the_desired_system():
    """The comparison above can fail: the passive plant departs from (14) at once."""
    plant = dict(m1=10.0, m2=0.2, k1=10.0, k2=3.0, c1=10.0, c2=2.0)
    c = cfg(design=dict(r1=2.0, r2=0.01, c1a=30.0))
    x0 = (0.05, -0.02, 0.3, 0.01)
    t, x = simulate_continuous(c.plant, lambda *a: 0.0, 1.0, 1e-3, x0=x0)
    f = desired_rhs_from_spec(plant, 2.0, 0.01, 30.0, 5.0, 0.0, -4.0)
    zero = lambda t: 0.0  # noqa: E731
    ref = solve_ivp(f, (0, 1.0), x0, t_eval=[1.0], args=(zero, zero), rtol=1e-10, atol=1e-12)
    assert np.max(np.abs(x[-1] - ref.y[:, -1])) > 1e-3


@pytest.mark.parametrize("name", ["ida_pbc", "passive", "pd", "skyhook"])
def test_registry_row_is_the_linear_part_of_the_force(name):
    """Each law's state-feedback row (used by the analysis) gives the force its function computes."""
    from tmd_control.core.law import LAWS, state_feedback_row

    c = cfg(control=dict(law=name, kp=5.0, kd=2.0, c_sky=30.0))
    g = make_design(c, check_sampled=False).gains  # linear plant: no cubic terms
    law = make_law(c.control, g)
    row, c_abs = state_feedback_row(c.control, g)
    m, z1dot = (0.013, -0.021, 0.4, -0.7), 0.35
    assert law(1.5, *m, z1dot) == pytest.approx(sum(r * x for r, x in zip(row, m)) + c_abs * z1dot, rel=1e-12)
    assert set(LAWS) == {"ida_pbc", "passive", "pd", "skyhook", "excitation"}


def test_excitation_law_is_the_signal_of_the_sample_time_and_has_no_feedback():
    """Law 'excitation' (identification): u(t) is the periodic multisine, whatever the state."""
    import math

    from tmd_control.core.law import state_feedback_row
    from tmd_control.core.params import ParameterError, config_from_dict

    base = {"plant": dict(m1=10.0, m2=0.2, k1=10.0, k2=3.0, c1=10.0, c2=2.0),
            "design": dict(r1=1.0, r2=1e-3, c1a=100.0),
            "control": dict(law="excitation", rate_hz=100.0)}
    with pytest.raises(ParameterError, match="excitation.amplitude"):
        config_from_dict(base)  # refused unless excitation.* is set
    c = config_from_dict({**base, "excitation": dict(amplitude=2.0, f_min=0.5, f_max=2.0, seed=3)})
    g = make_design(c, check_sampled=False).gains
    law = make_law(c.control, g)
    assert state_feedback_row(c.control, g) == ((0.0, 0.0, 0.0, 0.0), 0.0)
    # lines 0.5, 1.0, 1.5, 2.0 Hz, period 2 s = 200 samples: u(t + 2 s) = u(t), any state
    for k in (0, 7, 133):
        t = k / 100.0
        assert law(t, 0.1, -0.2, 0.3, 0.4, math.nan) == law(t + 2.0, -5.0, 1.0, 0.0, 9.0, math.nan)
    u = np.array([law(k / 100.0, 0.0, 0.0, 0.0, 0.0, math.nan) for k in range(200)])
    assert np.max(np.abs(u)) == pytest.approx(2.0, rel=1e-12)  # the amplitude is the peak
    spectrum = np.abs(np.fft.rfft(u)) / 100.0  # one-sided line amplitudes
    lines = np.argsort(spectrum)[-4:]
    assert sorted(lines) == [1, 2, 3, 4]  # harmonics 1..4 of 0.5 Hz, and nothing else
    assert np.allclose(spectrum[[1, 2, 3, 4]], spectrum[1], rtol=1e-9)  # equal amplitudes
    assert np.max(np.delete(spectrum, [1, 2, 3, 4])) < 1e-9 * spectrum[1]


def test_skyhook_refused_by_design_and_by_the_node_rules_with_one_message():
    from ros_helpers import controller_params
    from tmd_control.core.controller import active_from_params
    from tmd_control.core.law import LAWS
    from tmd_control.core.params import ParameterError

    d = make_design(cfg(control=dict(law="skyhook", c_sky=30.0)))
    assert not d.valid
    assert [(f.name, f.detail) for f in d.failures] == [("law_runs_on_rig", LAWS["skyhook"].rig_refusal)]
    with pytest.raises(ParameterError) as e:
        active_from_params(controller_params(**{"control.law": "skyhook", "control.c_sky": 30.0}))
    assert LAWS["skyhook"].rig_refusal in str(e.value)


def test_every_law_parameter_is_a_control_parameter():
    from dataclasses import fields

    from tmd_control.core.law import law_params
    from tmd_control.core.params import ControlParams
    from tmd_control.core.schema import CONTROL

    names = {f.name for f in fields(ControlParams)}
    assert {p.key for p in law_params()} == {"kp", "kd", "c_sky"} <= names
    assert {f"control.{k}" for k in ("kp", "kd", "c_sky", "law")} <= {p.name for p in CONTROL}  # declared by the node


def test_an_unknown_law_is_refused_by_the_lookup_as_by_the_schema():
    """law_spec (code that names a law itself) and the schema's check of control.law: one message."""
    from tmd_control.core.law import law_spec
    from tmd_control.core.params import ParameterError
    from tmd_control.core.schema import CONTROL

    [p] = [p for p in CONTROL if p.name == "control.law"]
    for refuse in (law_spec, p.check):
        with pytest.raises(ParameterError) as e:
            refuse("ida-pbc")
        assert str(e.value) == "control.law = 'ida-pbc': expected one of ida_pbc, passive, pd, skyhook, excitation"
