"""The fixed-rate loop: rate, overruns skipped (not replayed), clean stop, errors reported."""
import time

import pytest

from tmd_control.runtime.rate_loop import FixedRateLoop, apply_realtime

pytestmark = pytest.mark.timeout(30)


def test_rate_and_stop():
    ticks = []
    loop = FixedRateLoop(500.0, lambda k, d: ticks.append((k, time.perf_counter())))
    loop.start()
    time.sleep(0.5)
    assert loop.stop(1.0)
    n = len(ticks)
    assert 230 <= n <= 252  # 500 Hz for 0.5 s
    time.sleep(0.05)
    assert len(ticks) == n  # stopped


def test_overruns_are_counted_and_not_replayed():
    calls = []  # (k, time)

    def tick(k, deadline):
        calls.append((k, time.perf_counter()))
        if len(calls) == 11:
            time.sleep(0.0305)  # a stall of about 30 periods of 1 ms

    loop = FixedRateLoop(1000.0, tick)
    loop.start()
    time.sleep(0.2)
    loop.stop()
    assert loop.stats.overruns >= 1
    k_stall, t_stall = calls[10]
    k_next, t_next = calls[11]
    assert k_next >= k_stall + 30  # the missed ticks were skipped ...
    after = [t for _, t in calls[11:] if t < t_next + 0.005]
    assert len(after) <= 7  # ... not run in a burst: about one call a millisecond afterwards


def test_error_is_reported_and_ends_the_loop():
    errors = []

    def tick(k, deadline):
        if k == 3:
            raise RuntimeError("boom")

    loop = FixedRateLoop(1000.0, tick, on_error=errors.append)
    loop.start()
    time.sleep(0.05)
    assert not loop.running and str(errors[0]) == "boom"


def test_return_false_ends_the_loop_normally():
    calls = []

    def tick(k, deadline):
        calls.append(k)
        return len(calls) < 5  # the fifth call is the last

    loop = FixedRateLoop(1000.0, tick)
    loop.start()
    time.sleep(0.1)
    assert not loop.running and len(calls) == 5 and loop.stats.ticks == 5


def test_refused_realtime_settings_warn():
    warnings = apply_realtime(priority=0, cpu=10_000, lock_memory=False)
    assert warnings and "realtime.cpu = 10000" in warnings[0]


def test_phase_times_give_percentiles_per_phase():
    from tmd_control.runtime.rate_loop import PhaseTimes

    ph = PhaseTimes(("take", "law"), window=100)
    for i in range(1, 201):  # only the newest 100 are kept: take = 101..200 µs, law = 1 µs
        ph.add(i * 1e-6, 1e-6)
    s = ph.summary()
    assert s["take_p50_us"] == pytest.approx(150.5) and s["take_p99_us"] == pytest.approx(199.01)
    assert s["law_p50_us"] == pytest.approx(1.0) and set(s) == {"take_p50_us", "take_p99_us", "law_p50_us",
                                                                 "law_p99_us"}
    assert ph.summary(last=10)["take_p50_us"] == pytest.approx(195.5)
