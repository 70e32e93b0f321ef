"""Fault injection at the controller's sensor input: the real tmd-controller process, attacked.

A test node plays the plant's two sensor topics (pre-encoded CDR, so the test itself is
cheap) and records every actuator_force. Between attacks it sends a good, constant
reading; each attack then runs alone until the force is zero, and must leave it zero;
good input must bring the legitimate force back. Over the whole test every force is
finite and within the 200 N limit, the node stays up, and nothing prints a traceback.
"""
import math
import threading
import time

import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from ros_helpers import ROOT, force_of, wait_for
from tmd_control.recording import cdr

pytestmark = pytest.mark.timeout(120)
CTRL_YAML = f"{ROOT}/config/controller.yaml"
NAMES = ("main_mass", "tmd")
GOOD_X, GOOD_U = (0.01, 0.0), -30.27  # k_delta δ + k_x1 x1 = 2997 (-0.01) + (10 - 40) 0.01 (config/controller.yaml)
LIMIT = 200.0
S = 1_000_000_000


def js(stamp, names=NAMES, position=(), velocity=()):
    return cdr.encode_joint_state(stamp, names, position, velocity)


def pair(stamp, x=GOOD_X, v=(0.0, 0.0), names=NAMES, vstamp=None):
    return js(stamp, names, x), js(stamp if vstamp is None else vstamp, names, (), v)


HUGE_NAMES = [f"joint_{i}" for i in range(100_000)]
HUGE = js(0, HUGE_NAMES, [0.0] * 100_000)  # a well-formed 2 MB JointState
assert len(HUGE) > 2_000_000


def _attacks():
    """name → function(now_ns, k) returning (displacement bytes, velocity bytes)."""
    frozen = {}

    def frozen_stamp(now, k):  # the same stamp over and over, with new values each time
        frozen.setdefault("s", now)
        return pair(frozen["s"], (0.01 + 1e-4 * k, 0.0))

    def backwards(now, k):
        return pair(now - k * 2_000_000)

    return {
        "nan": lambda now, k: pair(now, (math.nan, 0.0)),
        "+inf": lambda now, k: pair(now, (0.01, math.inf)),
        "-inf velocity": lambda now, k: pair(now, v=(-math.inf, 0.0)),
        "wrong names": lambda now, k: pair(now, names=("a", "b")),
        "missing name": lambda now, k: (js(now, ("main_mass",), (0.01,)), js(now, ("main_mass",), (), (0.0,))),
        "duplicate names": lambda now, k: pair(now, names=("main_mass", "main_mass")),
        "wrong length": lambda now, k: (js(now, NAMES, (0.01,)), js(now, NAMES, (), (0.0, 0.0))),
        "undecodable": lambda now, k: (b"\x00\x01\x00\x00\xff\xff\xff", b"garbage"),
        "huge": lambda now, k: (HUGE, HUGE),
        "implausible 1e6": lambda now, k: pair(now, (1e6, 0.0)),
        "implausible 1e300": lambda now, k: pair(now, (0.0, 1e300)),
        "future 1 h": lambda now, k: pair(now + 3600 * S),
        "past 1 h": lambda now, k: pair(now - 3600 * S),
        "stamp 0": lambda now, k: pair(0),
        "backwards": backwards,
        "frozen with new values": frozen_stamp,
        "skewed stamps": lambda now, k: pair(now, vstamp=now - 5_000_000),
    }


class Feeder:
    """Sends one displacement/velocity pair every 2 ms as ``mode`` says; records the forces."""

    def __init__(self, ros):
        from geometry_msgs.msg import WrenchStamped
        from rclpy.node import Node

        self.node = ros.add(Node("attacker", context=ros.context))
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.pd = self.node.create_publisher(JointState, "relative_displacement", qos)
        self.pv = self.node.create_publisher(JointState, "relative_velocity", qos)
        self.forces: list[float] = []
        self.sub = self.node.create_subscription(WrenchStamped, "actuator_force",
                                                 lambda b: self.forces.append(force_of(b)[1]), qos, raw=True)
        self.attack = None  # None: good input
        self.paused = False
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)

    def connected(self):
        return self.pd.get_subscription_count() > 0 and self.sub.get_publisher_count() > 0

    def _run(self):
        k = 0
        while not self._stop.is_set():
            k += 1
            if not self.paused:
                now = time.time_ns()
                d, v = pair(now) if self.attack is None else self.attack(now, k)
                self.pd.publish(d)
                self.pv.publish(v)
            time.sleep(0.002)

    def start(self):
        self._th.start()

    def stop(self):
        self._stop.set()
        self._th.join(2)

    def settled(self, want, n=20):
        """The last ``n`` forces received since ``mark()`` all equal ``want``."""
        tail = self.forces[self.mark_at:][-n:]
        return len(tail) == n and all(abs(u - want) < 1e-9 for u in tail)

    def mark(self):
        self.mark_at = len(self.forces)


def test_every_bad_input_gives_zero_and_good_input_brings_the_force_back(procs, ros):
    ctrl = procs("tmd-controller", "--params-file", CTRL_YAML)
    f = Feeder(ros)
    assert wait_for(f.connected, 20)
    f.start()
    try:
        f.mark()
        assert wait_for(lambda: f.settled(GOOD_U), 10), f.forces[-5:]
        failed = {}  # every attack is tried; the test lists all that did not give zero
        for name, attack in _attacks().items():
            f.attack = attack
            f.mark()
            if not wait_for(lambda: f.settled(0.0), 5):
                failed[name] = f"force {f.forces[-1]:g} N, not zero"
            else:
                f.mark()
                assert wait_for(lambda: len(f.forces) - f.mark_at >= 50, 10), name
                if any(u != 0.0 for u in f.forces[f.mark_at:]):  # and it stays zero
                    failed[name] = "zero, then not zero"
            f.attack = None
            f.mark()
            assert wait_for(lambda: f.settled(GOOD_U), 10), (name, "did not recover", f.forces[-5:])
        assert ctrl.p.poll() is None, ctrl.text()
    finally:
        f.stop()
    assert not failed, failed
    assert all(math.isfinite(u) and abs(u) <= LIMIT for u in f.forces)
    ctrl.interrupt()
    assert ctrl.wait(5) == 0
    assert "Traceback" not in ctrl.text()


def test_bursts_of_10000_messages(procs, ros):
    """10,000 pairs as fast as they can be sent, good then bad: the node keeps up and recovers."""
    ctrl = procs("tmd-controller", "--params-file", CTRL_YAML)
    f = Feeder(ros)
    assert wait_for(f.connected, 20)
    f.start()
    try:
        f.mark()
        assert wait_for(lambda: f.settled(GOOD_U), 10)
        f.paused = True
        for values in ((0.01, 0.0), (math.nan, 0.0)):
            for _ in range(10_000):
                d, v = pair(time.time_ns(), values)
                f.pd.publish(d)
                f.pv.publish(v)
        f.paused = False
        f.mark()
        assert wait_for(lambda: f.settled(GOOD_U), 10), f.forces[-5:]
        assert ctrl.p.poll() is None
    finally:
        f.stop()
    assert all(math.isfinite(u) and abs(u) <= LIMIT for u in f.forces)
    ctrl.interrupt()
    assert ctrl.wait(5) == 0
    assert "Traceback" not in ctrl.text()
