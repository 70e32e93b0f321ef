"""The identification excitation: lines, amplitude, periodicity, seeds, refusals."""
import math

import numpy as np
import pytest

from tmd_control.core.excitation import Excitation, ExcitationParams, lines, one_period
from tmd_control.core.params import ParameterError


def test_multisine_has_equal_lines_exactly_in_the_band_and_nothing_else():
    p = ExcitationParams("multisine", amplitude=5.0, f_min=0.1, f_max=2.0, seed=3)
    u = one_period(p, 100.0)
    assert len(u) == 1000  # Tp = 1/f_min = 10 s at 100 Hz
    U = np.abs(np.fft.rfft(u))
    n = np.arange(len(U))
    band = (n >= 1) & (n <= 20)  # 0.1 ... 2.0 Hz in steps of 0.1 Hz
    assert np.allclose(U[band], U[band][0], rtol=1e-9)
    assert np.max(U[~band]) < 1e-9 * U[band][0]
    assert np.max(np.abs(u)) == pytest.approx(5.0, rel=1e-12)  # amplitude is the peak force
    assert list(lines(p)) == list(range(1, 21))


def test_seed_sets_the_phases():
    a = one_period(ExcitationParams("multisine", 1.0, 0.5, 5.0, seed=1), 50.0)
    b = one_period(ExcitationParams("multisine", 1.0, 0.5, 5.0, seed=1), 50.0)
    c = one_period(ExcitationParams("multisine", 1.0, 0.5, 5.0, seed=2), 50.0)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_chirp_sweeps_the_band_and_peaks_at_the_amplitude():
    p = ExcitationParams("chirp", amplitude=2.0, f_min=0.1, f_max=2.0)
    u = one_period(p, 200.0)
    assert np.max(np.abs(u)) == pytest.approx(2.0)
    P = np.abs(np.fft.rfft(u)) ** 2
    f = np.fft.rfftfreq(len(u), 1 / 200.0)
    assert P[(f >= 0.1) & (f <= 2.0)].sum() > 0.9 * P.sum()


def test_excitation_repeats_with_the_period_and_follows_the_sample_time():
    p = ExcitationParams("multisine", 3.0, 0.25, 4.0, seed=5)
    e = Excitation(p, 100.0)
    table = one_period(p, 100.0)
    for k in (0, 1, 17, 399):
        t = k / 100.0
        assert e(t) == table[k]
        assert e(t + 4.0) == table[k]  # Tp = 4 s
        assert e(t + 3 * 4.0) == table[k]
    # the multisine formula at t, independently
    n = np.arange(1, 17)
    phi = np.random.default_rng(5).uniform(0, 2 * math.pi, len(n))

    def raw(t):
        return np.sum(np.cos(2 * math.pi * n * t * 0.25 + phi))

    peak = max(abs(raw(k / 100.0)) for k in range(400))
    assert e(0.37) == pytest.approx(3.0 * raw(0.37) / peak, rel=1e-9)


@pytest.mark.parametrize("data, words", [
    ({"amplitude": 0.0}, "amplitude"),
    ({"amplitude": 1.0, "type": "square"}, "^excitation.type = 'square': expected one of multisine, chirp$"),
    ({"amplitude": 1.0, "f_min": 2.0, "f_max": 1.0}, "f_max"),
    ({"amplitude": 1.0, "f_min": -1.0}, "f_min"),
    ({"amplitude": 1.0, "seed": 1.5}, "seed"),
    ({"amplitude": 1.0, "colour": "red"}, "unknown"),
])
def test_bad_parameters_are_refused_with_the_name(data, words):
    with pytest.raises(ParameterError, match=words):
        ExcitationParams.from_dict(data)


def test_band_above_nyquist_and_fractional_period_are_refused():
    with pytest.raises(ParameterError, match="half the control rate"):
        one_period(ExcitationParams("multisine", 1.0, 0.1, 60.0), 100.0)
    with pytest.raises(ParameterError, match="whole number"):
        one_period(ExcitationParams("multisine", 1.0, 0.3, 2.0), 100.0)  # 1/0.3 s = 333.3 samples
