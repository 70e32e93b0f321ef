"""The controller's per-tick logic without ROS: checks, pairing, time base, zero force, limits."""
import math

import pytest

from conftest import cfg
from tmd_control.core.controller import Active, ControllerCore, InputPolicy, parse_joints
from tmd_control.core.design import make_design

NAMES = ["main_mass", "tmd"]
MS = 1_000_000  # ns


@pytest.fixture
def core():
    d = make_design(cfg(design=dict(r2=1e-3, c1a=50.0), control=dict(rate_hz=1000.0, force_limit=100.0)))
    return ControllerCore(Active.build(d, InputPolicy(sensor_timeout=0.02, max_stamp_skew=0.0015)))


def put(core, stamp, x, v, now=None):
    core.put_disp(parse_joints(stamp, 0, NAMES, x, "d"), now)
    core.put_vel(parse_joints(stamp, 0, NAMES, v, "v"), now)


def test_force_is_the_law_and_limited(core):
    put(core, 1, (0.01, 0.0), (0.0, 0.0))
    u, stamp, status = core.tick(1 + MS)
    # k_delta δ + k_x1 x1 with k_delta = 3 (1000 - 1), k_x1 = 10 - 10 = 0 (recommended design)
    assert (u, stamp, status) == (pytest.approx(-29.97), 1, "ok")
    put(core, 2, (0.1, 0.0), (0.0, 0.0))
    assert core.tick(2 + MS)[0::2] == (-100.0, "saturated")


def test_missing_bad_stale_skew_give_zero(core):
    assert core.tick(0) == (0.0, None, "missing")
    core.put_disp(parse_joints(1, 0, NAMES, (math.nan, 0.0), "d"))
    core.put_vel(parse_joints(1, 0, NAMES, (0.0, 0.0), "v"))
    assert core.tick(1)[0::2] == (0.0, "bad") and "non-finite" in core.counters.last_problem
    core.put_disp(parse_joints(2, 0, ["a", "b"], (0.0, 0.0), "d"))
    assert core.tick(2)[0::2] == (0.0, "bad") and "joint names" in core.counters.last_problem
    core.put_disp(parse_joints(3, 0, NAMES, (0.0,), "d"))
    assert core.tick(3)[0::2] == (0.0, "bad") and "1 values for 2 names" in core.counters.last_problem
    put(core, 4, (0.01, 0.0), (0.0, 0.0))
    assert core.tick(4 + 21 * MS)[0::2] == (0.0, "stale")  # 21 ms after its stamp
    assert core.counters.malformed == 3
    fresh = ControllerCore(core.active)  # 10 ms apart and no common stamp at all
    fresh.put_disp(parse_joints(10 * MS, 0, NAMES, (0.01, 0.0), "d"))
    fresh.put_vel(parse_joints(20 * MS, 0, NAMES, (0.0, 0.0), "v"))
    assert fresh.tick(20 * MS)[0::2] == (0.0, "skew") and "differ by 10.000 ms" in fresh.counters.last_problem


def test_one_sample_race_uses_the_newest_common_pair(core):
    put(core, 1000 * MS, (0.01, 0.0), (0.0, 0.0))
    core.put_disp(parse_joints(1001 * MS, 0, NAMES, (0.02, 0.0), "d"))  # velocity of step 2 not here yet
    u, stamp, status = core.tick(1001 * MS + MS // 2)
    assert status == "ok" and stamp == 1000 * MS and u == pytest.approx(-29.97)


def test_realtime_age_is_measured_from_the_stamp(core):
    """Age = now - header stamp: a sample received late but stamped recently is fresh, and
    one taken from the queue just now but stamped long ago is stale."""
    now = 3_600_000 * MS
    put(core, now - 19 * MS, (0.01, 0.0), (0.0, 0.0), now)
    assert core.tick(now)[2] == "ok"
    put(core, now - 30 * MS, (0.01, 0.0), (0.0, 0.0), now)  # older than the last: ignored
    assert core.counters.out_of_order == 2
    assert core.tick(now + 2 * MS)[0::2] == (0.0, "stale")  # the newest used is now 21 ms old
    past = ControllerCore(core.active)
    put(past, now - 3_600_000 * MS, (0.01, 0.0), (0.0, 0.0), now)  # stamped 1 h ago
    assert past.tick(now)[0::2] == (0.0, "stale")
    zero = ControllerCore(core.active)
    put(zero, 0, (0.01, 0.0), (0.0, 0.0), now)  # stamped at 0
    assert zero.tick(now)[0::2] == (0.0, "stale")


def test_future_stamps_are_refused(core):
    now = 3_600_000 * MS
    put(core, now + 3_600_000 * MS, (0.01, 0.0), (0.0, 0.0), now)  # 1 h ahead
    u, _, status = core.tick(now)
    assert (u, status) == (0.0, "bad") and "in the future" in core.counters.last_problem
    assert core.counters.future_stamp == 2
    put(core, now + 4 * MS, (0.01, 0.0), (0.0, 0.0), now)  # within the 5 ms tolerance
    assert core.tick(now)[0::2] == (pytest.approx(-29.97), "ok")
    # the refused future sample did not move the "newest accepted" mark: normal input goes on
    put(core, now + 5 * MS, (0.01, 0.0), (0.0, 0.0), now + 5 * MS)
    assert core.tick(now + 5 * MS)[2] == "ok"


def test_frozen_and_backwards_stamps_give_zero_once_stale(core):
    now = 1000 * MS
    put(core, now, (0.01, 0.0), (0.0, 0.0), now)
    assert core.tick(now)[2] == "ok"
    for k in range(1, 30):  # frozen stamp with new values, then stamps running backwards
        stamp = now if k < 15 else now - k * MS
        put(core, stamp, (0.02 + k, 0.0), (0.0, 0.0), now + k * MS)
        u, s, status = core.tick(now + k * MS)
        assert s == now  # the values sent with a repeated or older stamp are never used
        assert u == (pytest.approx(-29.97) if k <= 20 else 0.0), k
    assert core.counters.out_of_order == 2 * 29


def test_duplicate_stamp_with_new_values_is_ignored(core):
    put(core, 5 * MS, (0.01, 0.0), (0.0, 0.0), 5 * MS)
    put(core, 5 * MS, (0.05, 0.0), (0.0, 0.0), 5 * MS)
    assert core.tick(5 * MS)[0] == pytest.approx(-29.97)  # the first values, not the second


def test_implausible_readings_are_bad_input(core):
    for x in (1e6, -1e300, 1.0000001):
        c = ControllerCore(core.active)
        put(c, MS, (x, 0.0), (0.0, 0.0), MS)
        assert c.tick(MS)[0::2] == (0.0, "bad") and "implausible" in c.counters.last_problem
    c = ControllerCore(core.active)
    put(c, MS, (0.01, 0.0), (0.0, 11.0), MS)  # |ẋ2| > 10 m/s
    assert c.tick(MS)[0::2] == (0.0, "bad") and c.counters.implausible == 1
    put(c, 2 * MS, (0.01, 0.0), (0.0, 0.0), 2 * MS)  # good input again: the force resumes
    assert c.tick(2 * MS)[0::2] == (pytest.approx(-29.97), "ok")


def test_long_messages_are_refused_unread():
    names = ["main_mass", "tmd"] + [f"j{i}" for i in range(100_000)]
    s = parse_joints(1, 0, names, [0.0] * len(names), "d")
    assert s.error and "100002 joints, more than 64" in s.error


def test_other_joints_are_accepted_and_the_two_picked_by_name(core):
    """A driver that reports all of its joints ([floor, tmd, main_mass]): the two by name, in any
    order (the old check refused anything but exactly two joints)."""
    names = ["floor", "tmd", "main_mass"]
    core.put_disp(parse_joints(MS, 0, names, (0.5, 0.0, 0.01), "d"))
    core.put_vel(parse_joints(MS, 0, names, (9.0, 0.0, 0.0), "v"))
    # x1 = 0.01 (main_mass), x2 = 0: the law as in test_force_is_the_law_and_limited, -3 * 9.99 N
    assert core.tick(2 * MS)[0::2] == (pytest.approx(-29.97), "ok")
    s = parse_joints(1, 0, [f"j{i}" for i in range(62)] + NAMES, [0.0] * 62 + [0.25, 0.5], "d")
    assert (s.error, s.a, s.b) == (None, 0.25, 0.5)  # 64 joints: the bound, still accepted


def test_joint_names_are_a_parameter():
    s = parse_joints(1, 0, ["base_x", "damper_x"], (0.1, 0.2), "d", joints=("base_x", "damper_x"))
    assert (s.error, s.a, s.b) == (None, 0.1, 0.2)
    s = parse_joints(1, 0, NAMES, (0.1, 0.2), "d", joints=("base_x", "damper_x"))
    assert s.error and "lack ['base_x', 'damper_x']" in s.error and "input.joints" in s.error


def test_lockstep_has_no_wall_clock_age(core):
    """tick(None): the stamps are simulated time; a pair answered late is never stale."""
    put(core, 3_000 * MS, (0.01, 0.0), (0.0, 0.0))
    assert core.tick(None)[0::2] == (pytest.approx(-29.97), "ok")
    put(core, 2_999 * MS, (0.02, 0.0), (0.0, 0.0))  # out of order in simulated time: ignored
    assert core.tick(None)[1] == 3_000 * MS


def test_transport_latency_is_counted(core):
    core.put_disp(parse_joints(10 * MS, 10 * MS + 300_000, NAMES, (0.0, 0.0), "d"), 11 * MS)
    core.put_vel(parse_joints(10 * MS, 10 * MS + 500_000, NAMES, (0.0, 0.0), "v"), 11 * MS)
    c = core.counters
    assert (c.latency_count, c.latency_sum_ns, c.latency_max_ns) == (2, 800_000, 500_000)


def test_swap_is_whole(core):
    # u = c_x1 ẋ1 + c_delta (ẋ2 - ẋ1) with c_x1 = c1 - c1a, c_delta = (1 - r1/r2) c2 - 2 c4a/r2
    # = (1 - 1000) 2 - 2 (-2)/1e-3 = 2002 (recommended c4a = -c2 r1 = -2)
    put(core, 1, (0.0, 0.0), (0.01, 0.0))
    assert core.tick(1 + MS)[0] == pytest.approx((10 - 50) * 0.01 + 2002 * -0.01)  # c1a = 50
    old = core.active
    d = make_design(cfg(design=dict(r2=1e-3, c1a=60.0), control=dict(rate_hz=1000.0)))
    core.swap(Active.build(d, InputPolicy(0.02, 0.0015)))
    assert core.active is not old and core.active.design.params.c1a == 60.0
    assert core.tick(1 + MS)[0] == pytest.approx((10 - 60) * 0.01 + 2002 * -0.01)  # the next tick: c1a = 60


def test_lockstep_answers_each_step_once_when_its_pair_is_complete(core):
    """The pairing rule (answer_pair): a step is answered when its second message arrives, in
    either order, with that step's values; never twice. u = k_delta (x2 - x1), k_delta = 2997."""
    core.put_disp(parse_joints(1 * MS, 0, NAMES, (0.01, 0.0), "d"))
    assert core.answer_pair() is None  # its velocity is not here yet
    core.put_vel(parse_joints(1 * MS, 0, NAMES, (0.0, 0.0), "v"))
    assert core.answer_pair() == (pytest.approx(-29.97), 1 * MS, "ok")
    assert core.answer_pair() is None  # answered already
    core.put_vel(parse_joints(2 * MS, 0, NAMES, (0.0, 0.0), "v"))  # velocity first this time
    assert core.answer_pair() is None
    core.put_disp(parse_joints(2 * MS, 0, NAMES, (0.02, 0.0), "d"))
    assert core.answer_pair() == (pytest.approx(-59.94), 2 * MS, "ok")
    assert core.last_answered == 2 * MS


def test_lockstep_does_not_answer_a_mixed_or_repeated_pair(core):
    put(core, 5 * MS, (0.01, 0.0), (0.0, 0.0))
    assert core.answer_pair()[1] == 5 * MS
    core.put_disp(parse_joints(6 * MS, 0, NAMES, (0.03, 0.0), "d"))  # step 6's displacement, step 5's velocity
    assert core.answer_pair() is None
    put(core, 5 * MS, (0.05, 0.0), (0.0, 0.0))  # step 5 again: ignored by the core, not answered twice
    assert core.answer_pair() is None
    core.put_vel(parse_joints(6 * MS, 0, NAMES, (0.0, 0.0), "v"))
    assert core.answer_pair() == (pytest.approx(-2997 * 0.03), 6 * MS, "ok")


def test_lockstep_answers_a_refused_sample_with_zero_force(core):
    """A step whose sample is bad still gets its answer (zero force), so the plant never waits for it."""
    core.put_disp(parse_joints(7 * MS, 0, NAMES, (math.nan, 0.0), "d"))
    core.put_vel(parse_joints(7 * MS, 0, NAMES, (0.0, 0.0), "v"))
    assert core.answer_pair() == (0.0, 7 * MS, "bad")
