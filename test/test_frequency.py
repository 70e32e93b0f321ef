"""Transfer functions: closed forms vs state-space, the paper's printed errors, sampled data."""
import numpy as np
import pytest

from conftest import cfg
from tmd_control.core import frequency as fr
from tmd_control.core.design import make_design
from tmd_control.core.law import make_law
from tmd_plant_sim.disturbances import make_profile
from tmd_plant_sim.rig import simulate

W = fr.log_grid(1e-3, 1e4, 500)


def rel_err(a, b):
    return np.max(np.abs(a - b) / np.abs(b))


@pytest.mark.parametrize("k2", [3.0, 50.0])
def test_open_loop_closed_form_matches_state_space(k2):
    d = make_design(cfg(plant=dict(k2=k2)))
    numF, numz, den = fr.open_loop_tf(d.plant)
    GF0, Gz0 = fr.open_loop(d.plant, W)
    assert rel_err(fr.tf_response(numF, den, W), GF0) < 1e-9
    assert rel_err(fr.tf_response(numz, den, W), Gz0) < 1e-9
    # Gz0 = (c1 s + k1) GF0 (paper Section 4.4)
    assert rel_err((10 * 1j * W + 10) * GF0, Gz0) < 1e-9


@pytest.mark.parametrize("design", [
    dict(), dict(r1=3.0, r2=0.02, c1a=20.0),
    dict(r1=1.5, r2=0.05, c1a=40.0, c4a=-1.0, k1a=7.0, use_recommended=False)])
def test_closed_loop_closed_form_matches_state_space(design):
    d = make_design(cfg(design=design))
    numF, numz, den = fr.closed_loop_tf(d.plant, d.derived)
    GF, Gz = fr.closed_loop(d, W)
    assert rel_err(fr.tf_response(numF, den, W), GF) < 1e-9
    assert rel_err(fr.tf_response(numz, den, W), Gz) < 1e-9


def test_state_space_against_hand_written_plant_at_one_frequency():
    """Solve the equations of motion of Section 1 by hand at s = j: GF0 = Z1/F."""
    m1, m2, k1, k2, c1, c2 = 10, 0.2, 10, 3, 10, 2
    s = 1j
    # (m1 s² + (c1 + c2) s + k1 + k2) Z1 - (c2 s + k2) Z2 = F;  -(c2 s + k2) Z1 + (m2 s² + c2 s + k2) Z2 = 0
    M = np.array([[m1 * s * s + (c1 + c2) * s + k1 + k2, -(c2 * s + k2)],
                  [-(c2 * s + k2), m2 * s * s + c2 * s + k2]])
    Z = np.linalg.solve(M, [1.0, 0.0])
    GF0, _ = fr.open_loop(make_design(cfg()).plant, np.array([1.0]))
    assert GF0[0] == pytest.approx(Z[0], rel=1e-12)


def test_paper_printed_gf_numerator_and_a2_disagree_with_model():
    from tmd_control.tools.figures import printed_closed_loop_tf

    d = make_design(cfg())
    num_p, den_p = printed_closed_loop_tf(d)
    GF, _ = fr.closed_loop(d, W)
    assert rel_err(fr.tf_response(num_p, den_p, W), GF) > 1.0  # printed: wrong
    # GF(0) must be 1/k1 = 0.1 with k1a = k1/r1 (29): the static gain of the open loop
    GF_dc, _ = fr.closed_loop(d, np.array([1e-8]))
    assert abs(GF_dc[0]) == pytest.approx(0.1, rel=1e-5)


def test_single_mass_section2():
    numF, numz, den = fr.single_mass_tf(omega_n=2.0, zeta=0.5, m1=3.0)
    w = np.array([0.7])
    s = 1j * w
    m1, k1, c1 = 3.0, 3.0 * 4.0, 2 * 0.5 * 2.0 * 3.0  # k1 = m1 ωn², c1 = 2 ζ m1 ωn
    assert fr.tf_response(numF, den, w)[0] == pytest.approx(1 / (m1 * s[0] ** 2 + c1 * s[0] + k1))
    assert fr.tf_response(numz, den, w)[0] == pytest.approx(
        (c1 * s[0] + k1) / (m1 * s[0] ** 2 + c1 * s[0] + k1))


def test_sampled_response_tends_to_continuous_at_low_frequency():
    d = make_design(cfg(design=dict(r2=1e-3, c1a=50.0), control=dict(rate_hz=1000.0)))
    w = fr.log_grid(1e-3, 1.0, 50)
    sF, sz = fr.sampled_loop(d, w)
    GF, Gz = fr.closed_loop(d, w)
    assert rel_err(sF, GF) < 2e-3 and rel_err(sz, Gz) < 2e-3
    assert np.all(np.isnan(fr.sampled_loop(d, np.array([4000.0]))[0]))  # above Nyquist π fs


@pytest.mark.parametrize("which", ["F", "z0"])
def test_sampled_response_matches_time_domain_simulation(which):
    """A steady sine through the offline ZOH simulation has the predicted gain and phase."""
    d = make_design(cfg(design=dict(r2=1e-3, c1a=50.0), control=dict(rate_hz=500.0)))
    f_hz = 5.0
    w = 2 * np.pi * f_hz
    sig = make_profile({"type": "sine", "amplitude": 1.0 if which == "F" else 0.01, "frequency": f_hz})
    law = make_law(d.control, d.gains)
    kw = {"force": sig} if which == "F" else {"floor": sig}
    r = simulate(d.plant, law, 500.0, 60.0, delay_steps=1, **kw)
    t, y = r.t, r.z1
    m = t > 50.0  # steady state (slowest pole ~0.12 rad/s decays ~e^-6)
    basis = np.column_stack([np.sin(w * t[m]), np.cos(w * t[m]), np.ones(m.sum())])
    a, b, _ = np.linalg.lstsq(basis, y[m], rcond=None)[0]
    measured = (a + 1j * b) / (1.0 if which == "F" else 0.01)  # y ≈ Im(G e^{jwt})·A
    sF, sz = fr.sampled_loop(d, np.array([w]))
    G = sF[0] if which == "F" else sz[0]
    assert abs(measured) == pytest.approx(abs(G), rel=0.02)
    assert abs(np.angle(measured / G)) < 0.05
