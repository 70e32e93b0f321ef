"""Polled subscriptions (tmd_control.ros.polling): the owner's executor never waits on them.

A polled subscription's messages are taken by a loop (the controller's C or Python tick, the
plant's step); its QoS event handlers used to sit in the owner's executor's wait set, where
Fast DDS woke the executor at every sample. These tests check the executor's entities and
count its waits (numbers, not timings), and that an incompatible-QoS event still reaches its
callback through the poll.
"""
import threading
import time
import types

import pytest

from ros_helpers import wait_for

pytestmark = pytest.mark.ros


@pytest.fixture
def context():
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


class CountingExecutor:
    """A SingleThreadedExecutor spinning ``owner`` in a thread, counting its wait-set waits."""

    def __init__(self, context, owner, monkeypatch):
        import rclpy.executors as rex
        from rclpy.executors import SingleThreadedExecutor

        self.waits = 0
        real = rex._rclpy
        counter = self

        class WaitSet(real.WaitSet):
            def wait(self, timeout):
                counter.waits += 1
                return super().wait(timeout)

        proxy = types.SimpleNamespace(**{k: getattr(real, k) for k in dir(real) if not k.startswith("__")})
        proxy.WaitSet = WaitSet
        monkeypatch.setattr(rex, "_rclpy", proxy)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(owner)
        self._run = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while self._run:
            self.executor.spin_once(timeout_sec=0.1)

    def close(self):
        self._run = False
        self._thread.join(2.0)
        self.executor.shutdown(timeout_sec=1.0)


def _nodes(context):
    """An owner, its io node with one polled subscription (the rig's reliable data QoS), a peer node."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from tmd_control.ros.polling import SENSOR_QOS, PolledSubscription, io_node

    owner = Node("polling_owner", context=context)
    io = io_node(owner)
    poll = PolledSubscription(io, JointState, "/polling_test", SENSOR_QOS)
    peer = Node("polling_peer", context=context)
    return owner, io, poll, peer


def test_the_owners_executor_holds_no_entity_of_a_polled_subscription(context):
    owner, io, poll, peer = _nodes(context)
    try:
        handlers = poll.sub.event_handlers
        assert handlers, "rclpy made no event handler: nothing to check"
        held = set(map(id, owner.waitables)) | set(map(id, io.waitables))
        assert not held & set(map(id, handlers))
        assert poll.sub not in owner.subscriptions  # the io node holds it, and no executor spins that
        [timer] = owner.timers  # the events' poll, once a second
        assert timer.timer_period_ns == 1_000_000_000
    finally:
        io.destroy_node()
        assert list(owner.timers) == []
        owner.destroy_node()
        peer.destroy_node()


def test_samples_on_a_polled_subscription_do_not_wake_the_owners_executor(context, monkeypatch):
    """1,000 samples taken by the 'loop' (this thread): the executor's waits stay those of its own
    0.1 s spin timeout and the 1 s poll timer (before the fix: one wait or more per sample)."""
    from sensor_msgs.msg import JointState

    from tmd_control.ros.polling import SENSOR_QOS

    owner, io, poll, peer = _nodes(context)
    ex = CountingExecutor(context, owner, monkeypatch)
    pub = peer.create_publisher(JointState, "/polling_test", SENSOR_QOS)
    try:
        assert wait_for(lambda: pub.get_subscription_count() == 1, 20)
        msg = JointState(name=["a", "b"], position=[0.0, 0.0])
        before = ex.waits
        for _ in range(1000):  # as a 1 kHz loop: one sample, then a pause, then its take
            pub.publish(msg)
            time.sleep(0.001)
            wait_for(lambda: poll.drain_with_time() is not None, 1.0, 0.0002)
        waits = ex.waits - before
        assert poll.count >= 900  # the samples did arrive (a few may be drained together)
        assert waits < 100, f"the owner's executor waited {waits} times for {poll.count} samples"
    finally:
        ex.close()
        io.destroy_node()
        owner.destroy_node()
        peer.destroy_node()


def test_an_incompatible_qos_event_still_reaches_the_owner(context, monkeypatch):
    """A reliable polled subscription and a best-effort publisher: the event, polled by the owner's
    timer, is logged once and kept for /diagnostics (tmd_control.ros.qos.QosWatch)."""
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    from tmd_control.ros.qos import QosWatch

    owner, io, poll, peer = _nodes(context)
    ex = CountingExecutor(context, owner, monkeypatch)
    peer.create_publisher(JointState, "/polling_test", qos_profile_sensor_data)
    try:
        watch = QosWatch.of(owner)
        assert wait_for(lambda: "subscription /polling_test" in watch.events, 20, 0.05), watch.events
        assert "policy reliability" in watch.events["subscription /polling_test"]
    finally:
        ex.close()
        io.destroy_node()
        owner.destroy_node()
        peer.destroy_node()
