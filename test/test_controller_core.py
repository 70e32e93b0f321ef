"""The controller's per-tick logic without ROS: checks, pairing, zero force, limits."""
import math

import pytest

from conftest import cfg
from tmd_control.core.controller import Active, ControllerCore, parse_joints
from tmd_control.core.design import make_design

NAMES = ["main_mass", "tmd"]


@pytest.fixture
def core():
    d = make_design(cfg(design=dict(r2=1e-3, c1a=50.0), control=dict(rate_hz=1000.0, force_limit=100.0)))
    return ControllerCore(Active.build(d, sensor_timeout=0.02, max_stamp_skew=0.0015))


def put(core, stamp, x, v, t=0.0):
    core.put_disp(parse_joints(stamp, t, NAMES, x, "d"))
    core.put_vel(parse_joints(stamp, t, NAMES, v, "v"))


def test_force_is_the_law_and_limited(core):
    put(core, 1, (0.01, 0.0), (0.0, 0.0))
    u, stamp, status = core.tick(0.001)
    # k_delta δ + k_x1 x1 with k_delta = 3 (1000 - 1), k_x1 = 10 - 10 = 0 (recommended design)
    assert (u, stamp, status) == (pytest.approx(-29.97), 1, "ok")
    put(core, 2, (0.1, 0.0), (0.0, 0.0))
    assert core.tick(0.001)[0::2] == (-100.0, "saturated")


def test_missing_bad_stale_skew_give_zero(core):
    assert core.tick(0.0) == (0.0, None, "missing")
    core.put_disp(parse_joints(1, 0.0, NAMES, (math.nan, 0.0), "d"))
    core.put_vel(parse_joints(1, 0.0, NAMES, (0.0, 0.0), "v"))
    assert core.tick(0.0)[0::2] == (0.0, "bad") and "non-finite" in core.counters.last_problem
    core.put_disp(parse_joints(2, 0.0, ["a", "b"], (0.0, 0.0), "d"))
    assert core.tick(0.0)[0::2] == (0.0, "bad") and "joint names" in core.counters.last_problem
    core.put_disp(parse_joints(3, 0.0, NAMES, (0.0,), "d"))
    assert core.tick(0.0)[0::2] == (0.0, "bad") and "1 values for 2 names" in core.counters.last_problem
    put(core, 4, (0.01, 0.0), (0.0, 0.0), t=0.0)
    assert core.tick(0.021)[0::2] == (0.0, "stale")
    # the newest common pair (stamp 4) is stale too: pairing never resurrects old data
    core.put_disp(parse_joints(10_000_000, 1.0, NAMES, (0.01, 0.0), "d"))
    core.put_vel(parse_joints(20_000_000, 1.0, NAMES, (0.0, 0.0), "v"))
    assert core.tick(1.0)[0::2] == (0.0, "stale")
    fresh = ControllerCore(core.active)  # 10 ms apart and no common stamp at all
    fresh.put_disp(parse_joints(10_000_000, 1.0, NAMES, (0.01, 0.0), "d"))
    fresh.put_vel(parse_joints(20_000_000, 1.0, NAMES, (0.0, 0.0), "v"))
    assert fresh.tick(1.0)[0::2] == (0.0, "skew") and "differ by 10.000 ms" in fresh.counters.last_problem


def test_one_sample_race_uses_the_newest_common_pair(core):
    put(core, 1_000_000, (0.01, 0.0), (0.0, 0.0), t=1.0)
    core.put_disp(parse_joints(2_000_000, 1.001, NAMES, (0.02, 0.0), "d"))  # velocity of step 2 not here yet
    u, stamp, status = core.tick(1.0015)
    assert status == "ok" and stamp == 1_000_000 and u == pytest.approx(-29.97)


def test_swap_is_whole(core):
    # u = c_x1 ẋ1 + c_delta (ẋ2 - ẋ1) with c_x1 = c1 - c1a, c_delta = (1 - r1/r2) c2 - 2 c4a/r2
    # = (1 - 1000) 2 - 2 (-2)/1e-3 = 2002 (recommended c4a = -c2 r1 = -2)
    put(core, 1, (0.0, 0.0), (0.01, 0.0))
    assert core.tick(0.001)[0] == pytest.approx((10 - 50) * 0.01 + 2002 * -0.01)  # c1a = 50
    old = core.active
    d = make_design(cfg(design=dict(r2=1e-3, c1a=60.0), control=dict(rate_hz=1000.0)))
    core.swap(Active.build(d, 0.02, 0.0015))
    assert core.active is not old and core.active.design.params.c1a == 60.0
    assert core.tick(0.001)[0] == pytest.approx((10 - 60) * 0.01 + 2002 * -0.01)  # the next tick: c1a = 60
