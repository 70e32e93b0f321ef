"""The tuner's linear stage: stacked sampled FRFs, delay and box-vertex stability, the box readers."""
import math

import numpy as np
import pytest

from conftest import cfg
from tmd_control.core import model, tuning, tuning_choice
from tmd_control.core.design import make_design
from tmd_control.core.frequency import sampled_responses
from tmd_control.core.params import DesignParams, ParameterError, PlantParams
from tmd_control.core.sampled import sampled_stability

PLANT = PlantParams(10.0, 0.2, 10.0, 3.0, 10.0, 2.0)
DESIGNS = [DesignParams(1.0, 1e-3, 100.0, -2.0, 40.0, use_recommended=False),
           DesignParams(0.8, 3e-3, 50.0, -1.0, 20.0, use_recommended=False)]


def _rows(designs):
    ds = [make_design(cfg(design=dict(r1=d.r1, r2=d.r2, c1a=d.c1a, c4a=d.c4a, k1a=d.k1a, use_recommended=False),
                          control=dict(rate_hz=1000.0, delay_steps=1))) for d in designs]
    return ds, np.array([d.gains.measurement_row() for d in ds])


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_stacked_frf_equals_the_single_design_frf(delay):
    ds, rows = _rows(DESIGNS)
    w = np.array([0.5, 3.0, 20.0, 300.0])
    GF, Gz = tuning.sampled_frf(PLANT, rows, 1000.0, delay, w)
    for i, d in enumerate(ds):
        Kx, Kv = model.law_state_gain(PLANT, d.control, d.gains)
        gf, gz = sampled_responses(PLANT, Kx, Kv, 1000.0, delay, w)
        np.testing.assert_allclose(GF[i], gf, rtol=1e-9)
        np.testing.assert_allclose(Gz[i], gz, rtol=1e-9)


def test_linear_cost_of_the_passive_tmd_is_the_integral_of_its_frf():
    # flat spectrum on a band: the cost is Σ |G|² Δω on the grid; passive gains give the plant's own FRF
    sp = tuning.Spectra((0.1, 2.0), (0.2, 5.0), points=50)
    JF, Jz = tuning.linear_costs(PLANT, np.zeros((1, 4)), 1000.0, 1, sp)
    w = 2 * np.pi * np.geomspace(0.1, 2.0, 50)
    gf, _ = sampled_responses(PLANT, np.zeros(4), 0.0, 1000.0, 1, w)
    assert JF[0] == pytest.approx(np.sum(np.abs(gf) ** 2 * np.gradient(w)), rel=1e-9)
    assert Jz[0] > 0


def test_delay_radii_equal_the_scalar_sampled_check():
    ds, rows = _rows(DESIGNS)
    radii = tuning.sampled_radii(PLANT, rows, 1000.0, [1, 3])
    A, b, _ = model.plant_matrices(PLANT)
    for i, d in enumerate(ds):
        Kx, _ = d.kx()
        for j, delay in enumerate((1, 3)):
            r = sampled_stability(A, b, Kx, 1000.0, delay).spectral_radius
            assert radii[i, j] == pytest.approx(r, rel=1e-12)


def test_box_vertex_check_is_the_worst_vertex_of_the_scalar_check():
    ds, rows = _rows(DESIGNS)
    box = tuning.Box.percent(PLANT, 20.0)
    assert len(box.vertices()) == 64
    ok, worst = tuning.box_vertex_stable(box, rows, 1000.0, 1)
    for i in range(len(ds)):
        r = 0.0
        for p in box.vertices():  # the true plant is the vertex; the gains stay the nominal design's
            A, b, _ = model.plant_matrices(p)
            Kx = rows[i] @ model.measurement_matrices(p)[0]
            r = max(r, sampled_stability(A, b, Kx, 1000.0, 1).spectral_radius)
        assert worst[i] == pytest.approx(r, rel=1e-12)
        assert ok[i] == (r < 1)


def test_the_paper_design_is_refused_at_1khz_and_the_default_kept():
    # config/paper_k2_3.yaml: unstable at 1 kHz with one sample of delay (pole near -2059 rad/s)
    c = tuning.Candidates.of([DESIGNS[0], DesignParams(1.0, 1e-4, 500.0, use_recommended=True)], PLANT)
    st = tuning.evaluate_linear(PLANT, c, 1000.0, 1, 2, tuning.Box.percent(PLANT, 20.0))
    assert st.feasible.tolist() == [True, False]
    assert "unstable" in st.reason[1]
    assert st.floor_db[0] < 0 and st.force_db[0] < 0  # the default beats the passive TMD on both


def test_pareto_front_by_hand():
    a = np.array([0.0, 1.0, 2.0, 0.5, 3.0])
    b = np.array([3.0, 1.0, 0.0, 2.0, 0.0])
    assert tuning.pareto_front(a, b, np.ones(5, bool)).tolist() == [0, 3, 1, 2]


def test_same_seed_same_candidates_within_bounds():
    a = tuning.sample_candidates(100, PLANT, 5)
    b = tuning.sample_candidates(100, PLANT, 5)
    np.testing.assert_array_equal(a.r2, b.r2)
    assert np.all((a.r2 >= 3e-4) & (a.r2 <= 3e-2))
    rec = tuning.sample_candidates(10, PLANT, 5, use_recommended=True)
    np.testing.assert_allclose(rec.c4a, -PLANT.c2 * rec.r1)  # (26)
    np.testing.assert_allclose(rec.k1a, PLANT.k1 / rec.r1)  # (29)


def test_cubic_plants_search_beta1a_and_linear_plants_keep_it():
    cubic = PlantParams(10.0, 0.2, 10.0, 3.0, 10.0, 2.0, beta1=200.0, beta2=50.0)
    c = tuning.sample_candidates(64, cubic, 1)
    ratio = c.beta1a / (200.0 / c.r1)  # β1a_ref = β1/r1
    assert np.all((ratio >= 0.25) & (ratio <= 4.0)) and np.ptp(ratio) > 1.0
    assert np.all(tuning.sample_candidates(8, PLANT, 1, beta1a=0.0).beta1a == 0.0)


def test_identification_box_nested_flat_and_bad():
    nested = {"parameters": {"m1": {"estimate": 10.2, "ci95": [9.9, 10.5]},
                             "k2": {"estimate": 3.1, "ci95": [3.0, 3.3]}}}
    box = tuning.plant_from_identification(nested, PLANT)
    assert box.nominal.m1 == 10.2 and box.lo["m1"] == 9.9 and box.hi["k2"] == 3.3
    assert box.lo["c1"] == box.hi["c1"] == PLANT.c1  # not identified: nominal, no width
    assert len(box.vertices()) == 4
    flat = tuning.plant_from_identification({"m1": 11.0, "m2": {"estimate": 0.21, "ci95": [0.2, 0.22]}}, PLANT)
    assert flat.nominal.m1 == 11.0 and flat.hi["m2"] == 0.22
    with pytest.raises(ParameterError, match="lo <= estimate <= hi"):
        tuning.plant_from_identification({"m1": {"estimate": 10.0, "ci95": [11.0, 12.0]}}, PLANT)
    with pytest.raises(ParameterError, match="--uncertainty"):
        tuning.Box.percent(PLANT, math.nan)


def test_summaries_by_hand():
    att = np.array([[-10.0] * 19 + [0.0], [-8.0] * 20, [-9.0] * 19 + [math.nan]])
    worst = tuning_choice.summarise(att, "worst")
    assert worst.tolist() == [0.0, -8.0, math.inf]  # a failed run makes the design's summary +inf
    # numpy's linear percentile: position 0.95 * 19 = 18.05 between -10 (18th) and 0 (19th)
    assert tuning_choice.summarise(att, "p95")[0] == pytest.approx(-10.0 + 0.05 * 10.0)
    assert tuning_choice.attenuation_db(np.array([0.1]), np.array([1.0]))[0] == pytest.approx(-20.0)


# three designs, two samples each: A is best on the scenario but 2 dB worse than passive on the floor
SCENARIO = np.array([[-20.0, -19.0], [-15.0, -14.0], [-10.0, -9.0]])
FLOOR = np.array([[2.0, 1.0], [-6.0, -5.0], [-12.0, -11.0]])
FORCE = np.array([[-25.0, -24.0], [-16.0, -15.0], [-8.0, -7.0]])
NAMES = ["A", "B", "default"]


def _choose(scores=None, feasible=(True, True, True), **rule):
    scores = scores or tuning_choice.ChannelScores(SCENARIO, FLOOR, FORCE)
    return tuning_choice.choose(scores, np.array(feasible), tuning_choice.Rule(**rule), default=2, names=NAMES)


def test_the_default_rule_refuses_a_design_worse_than_passive_on_a_channel():
    assert _choose().index == 1  # A (scenario -19 dB worst) is 1..2 dB worse than passive on the floor
    assert _choose(floor_min_db=None).index == 0  # without the rule: A
    assert _choose(floor_min_db=-2.5).index == 0  # accepting 2.5 dB worse than passive: A again
    assert _choose(floor_min_db=5.5).index == 2  # B's floor (-5 worst, -5.05 p95) misses 5.5 dB: the default


def test_ranks_by_channel_and_balanced():
    assert _choose(rank="floor").index == 2  # the default is best on the floor alone: kept
    assert _choose(rank="force", floor_min_db=None).index == 0
    # balanced: the worse channel, A max(1.95, -24.05) = 1.95, B -5.05, default -7.05: the default
    assert _choose(rank="balanced").index == 2
    ch = _choose(rank="balanced", floor_min_db=None)
    np.testing.assert_allclose(ch.score, [1.95, -5.05, -7.05])


def test_nothing_eligible_beats_the_default_keeps_it_and_says_why():
    ch = _choose(feasible=(False, True, True), force_min_db=15.5)  # B's force (-15.05 p95) misses 15.5 dB
    assert ch.index == 2 and "no design meets the channel rule" in ch.reason and "kept" in ch.reason
    scores = tuning_choice.ChannelScores(np.array([[-20.0], [-15.0], [-17.0]]), np.array([[-1.0], [-1.0], [1.0]]),
                                         np.array([[-1.0], [-1.0], [-1.0]]))
    ch = _choose(scores, feasible=(False, True, True))  # B eligible but worse than the (ineligible) default
    assert ch.index == 2 and "no eligible design beats the shipped default" in ch.reason
    ch = _choose(scores, feasible=(False, True, False))
    assert ch.index == 1  # the default fails a hard constraint: the eligible design


def test_a_one_channel_scenario_ranks_and_checks_that_channel_only():
    floor_only = tuning_choice.ChannelScores(FLOOR, FLOOR, None)
    assert _choose(floor_only).index == 2
    with pytest.raises(ParameterError, match="no force disturbance"):
        _choose(floor_only, rank="force")
    with pytest.raises(ParameterError, match="tmd_tune.statistic"):
        tuning_choice.Rule(rank="p95")
