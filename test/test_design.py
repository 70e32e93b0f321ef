"""Design derivation and validation against the paper's numbers and hand calculation."""
import json
import math

import numpy as np
import pytest
from hypothesis import given, strategies as st
from scipy.signal import cont2discrete

from conftest import PAPER_PLANT, cfg
from tmd_control.core.design import make_design
from tmd_control.core.params import ParameterError, config_from_dict


def check(design, name):
    (c,) = [c for c in design.checks if c.name == name]
    return c


def test_paper_case_derived_parameters_by_hand():
    d = make_design(cfg()).derived
    # c4a = -c2 r1 = -2, k1a = k1/r1 = 10 (26), (29)
    assert d.c4a == -2.0 and d.k1a == 10.0
    # (22): c3a = (r1-1) c1a - (r1-r2)^2 c2/r2 - (2 r1/r2 - 1) c4a = -0.9999^2*2e4 + 19999*2
    assert d.c3a == pytest.approx(-0.99980001 * 20000 + 39998, rel=1e-12)
    # Lemma 1 form: c1a (r1-1) + c2 (r1^2/r2 + r1 - r2) = 2 (10000 + 1 - 1e-4)
    assert d.c3a == pytest.approx(20001.9998, rel=1e-12)
    assert d.k2a == pytest.approx(30000.0)  # k2/r2
    assert d.c2a == pytest.approx(2.0002)  # r2 c2 - c4a
    assert d.jf == pytest.approx(0.0002, rel=1e-9)  # -c4a - (r1 - r2) c2
    assert d.m1a == 10.0 and d.m2a == pytest.approx(2e-5)


def test_paper_case_gains_by_hand():
    g = make_design(cfg()).gains
    assert g.k_delta == pytest.approx(3 * (1e4 - 1))  # k2 (r1/r2 - 1) = 29997
    assert g.k_x1 == pytest.approx(0.0)  # k1 - r1 k1a
    assert g.c_delta == pytest.approx((1 - 1e4) * 2 + 4 / 1e-4)  # = 20002
    assert g.c_x1 == pytest.approx(-490.0)  # c1 - c1a
    assert g.beta_delta == 0.0 and g.beta_x1 == 0.0


def test_paper_case_poles_match_spec():
    # docs/ida-pbc-spec.md §4: about -2059, -1.46, -0.228, -0.0219 rad/s
    poles = sorted(z.real for z in make_design(cfg()).poles)
    for got, want in zip(poles, [-2059, -1.46, -0.228, -0.0219]):
        assert got == pytest.approx(want, rel=5e-3)
    assert all(abs(z.imag) < 1e-9 for z in make_design(cfg()).poles)


def test_cubic_gains_by_hand():
    c = cfg(plant=dict(beta1=100.0, beta2=7.0), design=dict(r1=2.0, r2=0.01, c1a=50.0, beta1a=30.0))
    g = make_design(c, check_sampled=False).gains
    assert g.beta_delta == pytest.approx(7.0 * (200 - 1))  # β2 (r1/r2 - 1)
    assert g.beta_x1 == pytest.approx(100.0 - 2 * 30.0)  # -(r1 β1a - β1)
    assert g.c_delta == pytest.approx((1 - 200) * 2 - 2 * (-4.0) / 0.01)


@given(r1=st.floats(0.05, 50), r2=st.floats(1e-5, 5), c1a=st.floats(0.01, 2000),
       c2=st.floats(0.01, 100))
def test_lemma1_cd_positive_iff_ratio(r1, r2, c1a, c2):
    c = cfg(plant=dict(c2=c2), design=dict(r1=r1, r2=r2, c1a=c1a))
    ratio_ok = r2 / r1 < c1a / c2
    if abs(r2 / r1 - c1a / c2) < 1e-9 * (c1a / c2):
        return  # on the boundary rounding decides
    assert check(make_design(c, check_sampled=False), "Cd_positive_definite").ok == ratio_ok


@given(r1=st.floats(0.1, 10), r2=st.floats(1e-4, 2), c1a=st.floats(0.5, 500),
       c4a=st.floats(-50, 50), k1a=st.floats(0.1, 100))
def test_cd_check_equals_eigenvalues_of_cd(r1, r2, c1a, c4a, k1a):
    """General c4a: the check must equal positive definiteness of Cd built from the spec."""
    c2 = PAPER_PLANT["c2"]
    c = cfg(design=dict(r1=r1, r2=r2, c1a=c1a, c4a=c4a, k1a=k1a, use_recommended=False))
    c2a = r2 * c2 - c4a
    c3a = (r1 - 1) * c1a - (r1 - r2) ** 2 * c2 / r2 - (2 * r1 / r2 - 1) * c4a
    Cd = np.array([[c1a + c2a + c3a, -c2a], [-c2a, c2a + c4a]])
    lam = np.linalg.eigvalsh(Cd)
    if abs(lam[0]) < 1e-7 * max(1.0, abs(lam[1])):
        return
    assert check(make_design(c, check_sampled=False), "Cd_positive_definite").ok == (lam[0] > 0)


plants = st.fixed_dictionaries(dict(
    m1=st.floats(0.5, 100), m2=st.floats(0.01, 10), k1=st.floats(0.5, 1000), k2=st.floats(0.1, 1000),
    c1=st.floats(0.1, 100), c2=st.floats(0.05, 50)))


@given(plant=plants, r1=st.floats(0.2, 20), frac=st.floats(0.01, 0.99), c1a=st.floats(0.1, 1000),
       cubic=st.booleans())
def test_random_valid_designs_are_accepted(plant, r1, frac, c1a, cubic):
    # r2 chosen inside Lemma 1's bound r2 < r1 c1a / c2
    r2 = frac * r1 * c1a / plant["c2"]
    extra = dict(beta1=5.0, beta2=3.0) if cubic else {}
    c = config_from_dict({"plant": {**plant, **extra},
                          "design": dict(r1=r1, r2=r2, c1a=c1a, beta1a=2.0 if cubic else 0.0),
                          "control": {}})
    d = make_design(c, check_sampled=False)
    assert d.valid, [x.detail for x in d.failures]


@pytest.mark.parametrize("design, name", [
    (dict(r1=-1.0), "r1_positive"),
    (dict(r2=-1e-3), "r2_positive"),
    (dict(use_recommended=False, c4a=-2.0, k1a=-5.0), "k1a_positive"),
    (dict(r2=1000.0, c1a=1.0), "Cd_positive_definite"),  # r2/r1 = 1000 > c1a/c2 = 0.5
    (dict(beta1a=-1.0), "beta1a_nonnegative"),
])
def test_each_invalid_condition_is_named(design, name):
    d = make_design(cfg(design=design), check_sampled=False)
    assert not d.valid
    assert name in [c.name for c in d.failures]
    bad = check(d, name)
    assert str(bad.value) in bad.detail or f"{bad.value:g}" in bad.detail


def test_cubic_plant_needs_positive_beta1a():
    d = make_design(cfg(plant=dict(beta1=10.0), design=dict(beta1a=0.0)), check_sampled=False)
    assert [c.name for c in d.failures] == ["beta1a_positive"]


def test_every_violation_is_reported_not_just_the_first():
    d = make_design(cfg(design=dict(r1=-1.0, r2=-1e-3)), check_sampled=False)
    names = {c.name for c in d.failures}
    assert {"r1_positive", "r2_positive"} <= names


def test_zero_r2_is_refused_without_traceback():
    d = make_design(cfg(design=dict(r2=0.0)))
    assert not d.valid and "r2_positive" in [c.name for c in d.failures]


def test_recommended_conflict_is_a_parameter_error():
    with pytest.raises(ParameterError, match=r"design.c4a = 5 conflicts with use_recommended"):
        make_design(cfg(design=dict(c4a=5.0)))


def _independent_rho(c, rate, delay):
    """Spectral radius from scipy's ZOH and a buffer of past states (not of past forces)."""
    p = c.plant
    m1, m2, k1, k2, c1, c2 = p.m1, p.m2, p.k1, p.k2, p.c1, p.c2
    # plant in (x1, x2, v1, v2) coordinates with the floor at rest
    A = np.array([[0, 0, 1, 0], [0, 0, 0, 1],
                  [(-k1 - k2) / m1, k2 / m1, (-c1 - c2) / m1, c2 / m1],
                  [k2 / m2, -k2 / m2, c2 / m2, -c2 / m2]])
    B = np.array([[0], [0], [1 / m1], [0]])
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), 1 / rate, method="zoh")
    g = make_design(c, check_sampled=False).gains
    K = np.array([[g.k_x1 - g.k_delta, g.k_delta, g.c_x1 - g.c_delta, g.c_delta]])
    n = 4 * (delay + 1)
    M = np.zeros((n, n))
    M[:4, :4] = Ad
    M[:4, 4 * delay:4 * delay + 4] += Bd @ K  # u[k] = K x[k - delay]
    for i in range(delay):
        M[4 * (i + 1):4 * (i + 2), 4 * i:4 * i + 4] = np.eye(4)
    return max(abs(np.linalg.eigvals(M)))


def test_paper_case_sampled_unstable_at_1khz_stable_at_10khz():
    for rate, stable in ((1000.0, False), (10000.0, True)):
        c = cfg(control=dict(rate_hz=rate, delay_steps=1))
        d = make_design(c)
        assert d.sampled.stable is stable
        assert check(d, "sampled_stable").ok is stable
        assert d.sampled.spectral_radius == pytest.approx(_independent_rho(c, rate, 1), abs=1e-9)


@pytest.mark.parametrize("delay", [0, 1, 2, 5])
def test_sampled_radius_matches_independent_construction(delay):
    c = cfg(design=dict(r2=1e-3, c1a=50.0), control=dict(rate_hz=1000.0, delay_steps=delay))
    assert make_design(c).sampled.spectral_radius == pytest.approx(_independent_rho(c, 1000.0, delay),
                                                                   abs=1e-10)


def test_max_stable_delay_is_the_last_stable_one():
    c = cfg(design=dict(r2=1e-3, c1a=50.0), control=dict(rate_hz=1000.0))
    dmax = make_design(c).sampled.max_stable_delay_steps
    assert dmax is not None and dmax >= 1
    assert _independent_rho(c, 1000.0, dmax) < 1 < _independent_rho(c, 1000.0, dmax + 1)


def test_shipped_default_is_valid_at_1khz_one_delay(config_dir):
    from tmd_control.core.report import load_design

    d = load_design(f"{config_dir}/controller.yaml")
    assert d.control.rate_hz == 1000.0 and d.control.delay_steps == 1
    assert d.valid
    p = d.params
    same = cfg(design=dict(r1=p.r1, r2=p.r2, c1a=p.c1a, c4a=p.c4a, k1a=p.k1a, use_recommended=False),
               control=dict(rate_hz=1000.0))
    assert d.sampled.spectral_radius == pytest.approx(_independent_rho(same, 1000.0, 1), abs=1e-10)
    assert d.sampled.max_stable_delay_steps >= 3


@pytest.mark.parametrize("name", ["paper_k2_3.yaml", "paper_k2_50.yaml"])
def test_shipped_paper_cases_validate_at_their_rate(config_dir, name):
    from tmd_control.core.report import load_design

    d = load_design(f"{config_dir}/{name}")
    assert d.valid
    assert not load_design(f"{config_dir}/{name}", rate=1000.0).valid


def test_continuous_poles_equal_roots_of_hand_polynomial():
    """Denominator under (26), (29): m1 m2 s^4 + a3 s^3 + a2 s^2 + a1 s + a0 (derived by hand)."""
    m1, m2, k1, k2, c2 = 10, 0.2, 10, 3, 2
    r1, r2, c1a = 2.0, 1e-3, 50.0
    a = [m1 * m2, m2 * c1a + m1 * c2 + (2 + r1 / r2) * m2 * c2,
         c1a * c2 + k1 * m2 + k2 * m1 + r1 / r2 * k2 * m2, c1a * k2 + c2 * k1, k1 * k2]
    want = np.sort_complex(np.roots(a))
    got = np.sort_complex(np.array(make_design(cfg(design=dict(r1=r1, r2=r2, c1a=c1a))).poles))
    assert np.allclose(got, want, rtol=1e-9)
    assert math.isfinite(got[0].real)


def test_recorded_design_decodes_to_the_same_design():
    from tmd_control.core.design import Design

    d = make_design(cfg(control=dict(law="pd", kp=3.0, kd=1.0, c_sky=2.0)))
    back = Design.from_dict(json.loads(json.dumps(d.as_dict())))
    assert back.gains == d.gains and back.control == d.control and back.plant == d.plant
    with pytest.raises(ParameterError, match="recorded design"):
        Design.from_dict({"gains": {}})
    with pytest.raises(ParameterError, match="control.law = 'lqr'"):
        Design.from_dict({**d.as_dict(), "control": {**d.as_dict()["control"], "law": "lqr"}})
