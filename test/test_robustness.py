"""Parameter-mismatch margins: edges checked by Routh-Hurwitz and by the unbatched sampled-data path."""
import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.linalg import expm

from conftest import ROOT, cfg
from tmd_control.core import model, robustness as rob
from tmd_control.core.design import make_design
from tmd_control.core.params import ParameterError, config_from_dict, load_yaml
from tmd_control.core.report import design_json, robustness_of, text_report
from tmd_control.core.frequency import log_grid
from tmd_control.core.sampled import (expm_batch, loop_matrix, loop_matrix_batch, spectral_radius,
                                      zoh_discretise, zoh_discretise_batch)

DEFAULT = os.path.join(ROOT, "config", "controller.yaml")


def default_design(**control):
    p = load_yaml(DEFAULT)
    return make_design(config_from_dict({**p, "control": {**p["control"], **control}}))


def scaled(plant, **f):
    return dataclasses.replace(plant, **{k: getattr(plant, k) * v for k, v in f.items()})


def routh_hurwitz_stable(design, plant) -> bool:
    """Closed-loop stability from the quartic det[[P1, -G], [m2 s², P2]] written out by hand.

    m1 ẍ1 = -k1 x1 + k2 δ - c1 ẋ1 + c2 δ̇ + u, m2 (ẍ1 + δ̈) = -k2 δ - c2 δ̇, with the nominal
    gains u = k_x1 x1 + k_delta δ + c_x1 ẋ1 + c_delta δ̇ on the true plant.
    """
    g = design.gains
    m1, m2, k1, k2, c1, c2 = plant.m1, plant.m2, plant.k1, plant.k2, plant.c1, plant.c2
    b1, b0 = c1 - g.c_x1, k1 - g.k_x1
    a4 = m1 * m2
    a3 = m1 * c2 + b1 * m2 + m2 * (c2 + g.c_delta)
    a2 = m1 * k2 + b1 * c2 + b0 * m2 + m2 * (k2 + g.k_delta)
    a1 = b1 * k2 + b0 * c2
    a0 = b0 * k2
    return (min(a4, a3, a2, a1, a0) > 0 and a3 * a2 > a4 * a1
            and a3 * a2 * a1 > a4 * a1 ** 2 + a3 ** 2 * a0)


def sampled_rho(design, plant) -> float:
    """Spectral radius with the unbatched core/sampled.py path (scipy expm) on the true plant."""
    Kx, _ = model.law_state_gain(plant, design.control, design.gains)
    A, b, _ = model.plant_matrices(plant)
    Ad, bd = zoh_discretise(A, b, 1.0 / design.control.rate_hz)
    return spectral_radius(loop_matrix(Ad, bd, Kx, design.control.delay_steps))


# a design with continuous edges inside the span (c1a = 5 leaves little floor damping)
SOFT = dict(design=dict(r1=1.0, r2=1e-3, c1a=5.0), control=dict(rate_hz=1000.0))


def test_continuous_edges_match_routh_hurwitz():
    design = make_design(cfg(**SOFT))
    span = (0.01, 100.0)
    r = robustness_of(design, span, 0.2)
    edges_found = 0
    for name, intervals in r.continuous.ranges.items():
        inside = lambda f: any(lo <= f <= hi for lo, hi in intervals)  # noqa: E731
        for f in np.geomspace(*span, 60):
            near = any(min(abs(f - lo), abs(f - hi)) < 1e-3 for lo, hi in intervals)
            if not near:
                assert routh_hurwitz_stable(design, scaled(design.plant, **{name: f})) == inside(f), (name, f)
        for lo, hi in intervals:
            for edge, stable_side in ((lo, +1), (hi, -1)):
                if edge in span:
                    continue
                edges_found += 1
                # bisect Routh-Hurwitz independently
                a, b = edge + stable_side * 1e-2, edge - stable_side * 1e-2
                assert routh_hurwitz_stable(design, scaled(design.plant, **{name: a}))
                assert not routh_hurwitz_stable(design, scaled(design.plant, **{name: b}))
                while abs(a - b) > 1e-9:
                    m = 0.5 * (a + b)
                    if routh_hurwitz_stable(design, scaled(design.plant, **{name: m})):
                        a = m
                    else:
                        b = m
                assert abs(a - edge) <= 1e-4, (name, edge, a)
    assert edges_found >= 2  # c1 and c2 have a lower edge for this design


def test_sampled_edge_checked_with_unbatched_path():
    design = default_design()
    r = robustness_of(design)
    (lo, hi), = r.sampled.ranges["m1"]
    assert 0.2 < lo < 0.3 and hi == 5.0  # the default design loses the sampled loop below ~0.21 m1
    assert sampled_rho(design, scaled(design.plant, m1=lo)) < 1.0
    assert sampled_rho(design, scaled(design.plant, m1=lo + 2e-4)) < 1.0
    assert sampled_rho(design, scaled(design.plant, m1=lo - 2e-4)) > 1.0
    # hand estimate: the velocity feedback on m1, c = c_delta - c_x1, with one sample of delay
    # needs c Ts / m1 < 1 (spec Section 10), i.e. factor > c Ts / m1
    g = design.gains
    assert lo == pytest.approx((g.c_delta - g.c_x1) / design.control.rate_hz / design.plant.m1, rel=0.02)
    for name in ("k1", "c1", "m2", "k2", "c2"):
        assert r.sampled.ranges[name] == [[0.2, 5.0]]
        for f in (0.2, 1.0, 5.0):
            assert sampled_rho(design, scaled(design.plant, **{name: f})) < 1.0


def test_box_vertices_and_interior():
    design = default_design()
    r = robustness_of(design, box=0.2)
    for kind, rep in (("continuous", r.continuous), ("sampled", r.sampled)):
        margins = []
        for v in rob.box_vertices(0.2):
            p = scaled(design.plant, **dict(zip(rob.PARAMS, v)))
            if kind == "sampled":
                margins.append(sampled_rho(design, p) - 1.0)
            else:
                Kx, _ = model.law_state_gain(p, design.control, design.gains)
                margins.append(max(np.linalg.eigvals(model.closed_loop_matrices(p, Kx, 0.0)[0]).real))
        assert len(margins) == 64
        assert rep.worst_margin == pytest.approx(max(margins), rel=1e-9, abs=1e-12)
        worst = rob.box_vertices(0.2)[int(np.argmax(margins))]
        assert list(rep.worst_vertex.values()) == pytest.approx(list(worst))
        assert rep.box_stable == (max(margins) < 0)
        assert rep.interior_worst_margin <= rep.worst_margin  # no interior point is worse
    assert r.sampled.box_stable and r.continuous.box_stable


def test_uniform_box_is_the_first_unstable_box():
    design = default_design()
    r = robustness_of(design)
    p = r.sampled.uniform_box
    assert 0.5 < p < 0.99

    def worst(q):
        return max(sampled_rho(design, scaled(design.plant, **dict(zip(rob.PARAMS, v))))
                   for v in rob.box_vertices(q))

    assert worst(p) < 1.0
    assert worst(p + 2e-4) > 1.0
    for q in np.linspace(0.01, p, 8):
        assert worst(q) < 1.0
    assert r.continuous.uniform_box == rob.UNIFORM_MAX  # the search limit: continuous loop survives ±99 %
    for q in (0.5, 0.9, 0.99):
        for v in rob.box_vertices(q):
            assert routh_hurwitz_stable(design, scaled(design.plant, **dict(zip(rob.PARAMS, v))))


def test_paper_case_at_1khz_is_unstable_everywhere_sampled():
    # spec Section 6: r2 = 1e-4 is unstable at 1 kHz with one sample of delay; the range excludes 1
    design = make_design(cfg(control=dict(rate_hz=1000.0, delay_steps=1)))
    r = robustness_of(design)
    assert not any(lo <= 1.0 <= hi for lo, hi in r.sampled.ranges["m1"])
    assert r.sampled.uniform_box == 0.0 and not r.sampled.box_stable
    assert sampled_rho(design, design.plant) > 1.0


def test_batched_zoh_matches_scipy():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(20, 5, 5)) * np.array([0.01, 1.0, 3.0, 10.0] * 5)[:, None, None]
    E = expm_batch(X)
    for i in range(20):
        assert np.allclose(E[i], expm(X[i]), rtol=1e-12, atol=1e-13 * np.abs(expm(X[i])).max())
    A = np.stack([model.plant_matrices(scaled(cfg().plant, m1=f))[0] for f in (0.5, 1.0, 2.0)])
    b = np.tile([0.0, 0.0, 1.0, 0.0], (3, 1))
    Ad, bd = zoh_discretise_batch(A, b, 1e-3)
    Kx = rng.normal(size=(3, 4))
    for i in range(3):
        Ad1, bd1 = zoh_discretise(A[i], b[i], 1e-3)
        assert np.allclose(Ad[i], Ad1, rtol=1e-12, atol=1e-15)
        assert np.allclose(bd[i], bd1[:, 0], rtol=1e-12, atol=1e-18)
        for d in (0, 1, 3):
            assert np.allclose(loop_matrix_batch(Ad, bd, Kx, d)[i], loop_matrix(Ad1, bd1, Kx[i], d), atol=1e-14)


def test_min_box_is_a_design_check():
    ok = default_design(min_box=0.2)
    assert ok.valid
    check, = [c for c in ok.checks if c.name == "sampled_min_box"]
    assert check.ok and check.value < 1.0
    bad = default_design(min_box=0.85)  # the sampled loop is lost near ±79 %
    check, = [c for c in bad.checks if c.name == "sampled_min_box"]
    assert not check.ok and check.value > 1.0
    assert "85 %" in check.detail and "spectral radius" in check.detail
    assert not bad.valid
    assert not any(c.name == "sampled_min_box" for c in default_design().checks)  # off by default


@pytest.mark.parametrize("value", [1.0, -0.1, "x", True])
def test_min_box_bad_values_are_refused(value):
    with pytest.raises(ParameterError, match="control.min_box"):
        default_design(min_box=value)


def test_ros_schema_declares_min_box():
    pytest.importorskip("rcl_interfaces")
    from tmd_control.ros import params as rp

    p, = [p for p in rp.CONTROL if p.name == "control.min_box"]
    assert p.default == 0.0 and isinstance(p.default, float)


def test_cubic_design_notes_the_linearisation():
    design = make_design(cfg(plant=dict(beta1=100.0, beta2=100.0), design=dict(beta1a=100.0)))
    r = robustness_of(design)
    assert "linearisation" in r.note
    assert "robustness" in design_json(design, log_grid(points=10))
    assert "parameter mismatch" in text_report(design)


def run(*args):
    return subprocess.run([sys.executable, "-m", "tmd_control.tools.design", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_cli_keys_and_options():
    r = run("config/controller.yaml", "--json", "--points", "20", "--span", "0.5", "2", "--box", "0.1")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    rb = out["robustness"]
    assert rb["span"] == [0.5, 2.0] and rb["box"] == 0.1
    for kind in ("continuous", "sampled"):
        R = rb[kind]
        assert set(R) >= {"ranges", "box_stable", "box_worst", "uniform_box"}
        assert set(R["ranges"]) == {"m1", "k1", "c1", "m2", "k2", "c2"}
        assert set(R["box_worst"]) == {"vertex", "margin"}
        assert set(R["box_worst"]["vertex"]) == set(R["ranges"])
        assert set(R["box_worst"]["vertex"].values()) <= {0.9, 1.1}
    assert set(out["iss"]) >= {"eps_intervals", "eps", "alpha", "bounds", "peak_to_peak"}


@pytest.mark.parametrize("args", [("--span", "2", "5"), ("--span", "0", "5"), ("--box", "1.5"), ("--box", "0")])
def test_cli_bad_span_or_box(args):
    r = run("config/controller.yaml", *args)
    assert r.returncode == 1
    assert "tmd-design: --span/--box" in r.stderr and "Traceback" not in r.stderr
