"""Subscriptions polled from a fixed-rate loop instead of an executor (ROS layer).

rclpy's executor rebuilds its wait set in Python for every message (about 100 µs each
here) and holds the GIL while it does, which is what made the 1 kHz loops jitter. A
fixed-rate loop takes the messages itself: the subscriptions live on a hidden helper node
(name starting with '_', so ``ros2 node list`` does not show it) that no executor spins;
``drain_with_time()`` takes every waiting message and keeps the newest (the controller's
sensors), ``take_all()`` returns them all in order (the plant's commands, each placed at
the time it was sent), as raw CDR bytes.
"""
from __future__ import annotations

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

#: the rig's data topics: reliable, with room for a slow reader (a recorder, a test) to catch up
SENSOR_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
#: ``recorder_progress`` (lockstep flow control, ``sim.recorder_lag``, which must stay below
#: SENSOR_QOS's depth): only the newest matters, and it must arrive (a waiting plant needs it)
PROGRESS_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
#: latched topics (``design``): a late subscriber still gets the newest message
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


class PolledSubscription:
    """A raw subscription whose messages are taken by ``drain_with_time()`` or ``take_all()``, never by an executor."""

    def __init__(self, node: Node, msg_type, topic: str, qos):
        self.sub = node.create_subscription(msg_type, topic, lambda _: None, qos, raw=True)
        self.count = 0  #: messages taken so far
        self.lost = 0  #: messages missing between the publisher's sequence numbers (``take_all``)
        self.sequenced = False  #: the middleware reports publication sequence numbers
        self._seq: int | None = None

    def count_lost(self, info: dict) -> None:
        """Count the messages missing before this one: the gap in the publisher's sequence numbers
        (every message a writer sends gets the next one, so a gap is a message that never reached
        us, whether a queue wrapped or the transport dropped it). One publisher per topic: a
        sequence number that goes back (a new publisher) restarts the count."""
        seq = info.get("publication_sequence_number")
        if seq is None:
            return
        self.sequenced = True
        if self._seq is not None and seq > self._seq + 1:
            self.lost += seq - self._seq - 1
        self._seq = seq

    def forget_sequence(self) -> None:
        """Stop a gap being counted across a change of publishers (the next message starts afresh)."""
        self._seq = None

    def drain_with_time(self) -> tuple[bytes, int] | None:
        """Take all waiting messages; the newest one's (bytes, DDS receive time [ns, system clock]),
        or None if none waited."""
        newest = None
        handle = self.sub.handle
        with handle:
            while True:
                got = handle.take_message(self.sub.msg_type, True)
                if got is None:
                    return None if newest is None else (newest[0], int(newest[1].get("received_timestamp", 0)))
                newest = got
                self.count += 1

    def take_all(self) -> list[tuple[bytes, dict]]:
        """Take every waiting message: (bytes, info) with info['received_timestamp'] and
        info['source_timestamp'] [ns, system clock] (rclpy's message info)."""
        out = []
        handle = self.sub.handle
        with handle:
            while True:
                got = handle.take_message(self.sub.msg_type, True)
                if got is None:
                    break
                out.append(got)
        self.count += len(out)
        return out


def io_node(owner: Node, suffix: str = "io") -> Node:
    """A hidden, unspun node in the owner's context and namespace, for polled subscriptions."""
    return Node(f"_{owner.get_name()}_{suffix}", namespace=owner.get_namespace(), context=owner.context,
                start_parameter_services=False, enable_rosout=False)


class Waiter:
    """Blocks a thread until one of some polled subscriptions has a message: one rcl wait set,
    no executor (rclpy's executor rebuilds its wait set in Python for every callback, which
    capped a lockstep run near 750 steps/s). ``wake()`` ends a wait from another thread."""

    def __init__(self, context, subs: list[PolledSubscription]):
        from rclpy.guard_condition import GuardCondition
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        self.context, self.subs = context, subs
        self._gc = GuardCondition(None, None, context=context)
        self._ws = _rclpy.WaitSet(len(subs), 1, 0, 0, 0, 0, context.handle)

    def wait(self, timeout: float) -> bool:
        """Wait up to ``timeout`` seconds; True when a subscription has a message to take."""
        from contextlib import ExitStack

        ws = self._ws
        with ExitStack() as stack:
            stack.enter_context(self.context.handle)
            for s in self.subs:
                stack.enter_context(s.sub.handle)
            stack.enter_context(self._gc.handle)
            ws.clear_entities()
            for s in self.subs:
                ws.add_subscription(s.sub.handle)
            ws.add_guard_condition(self._gc.handle)
            ws.wait(max(0, int(timeout * 1e9)))
            return bool(ws.get_ready_entities("subscription"))

    def wake(self) -> None:
        self._gc.trigger()

    def destroy(self) -> None:
        self._gc.destroy()
