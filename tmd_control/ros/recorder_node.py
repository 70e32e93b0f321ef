"""The recorder node ``tmd_recorder``: topics in, a rosbag2 MCAP bag out (ROS layer).

Messages are taken serialized (no deserialize/serialize round trip) by a polling loop
(tmd_control.ros.polling) and written by tmd_control.recording.bag. log_time is the DDS receive time
(``recorder.time: wall``) or the simulated time (``sim``: the header stamp of the rig's
topics, the newest /clock for the rest); publish_time is the header stamp where the
message has one. SIGINT/SIGTERM finish the file and metadata.yaml; a disk error stops
the recording with an error, never silently.
"""
from __future__ import annotations

from tmd_control.ros.quiet_start import quiet_until_running

quiet_until_running(__name__)  # first: a Ctrl-C during the heavy imports below exits quietly

import os
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from tmd_control.recording import cdr
from tmd_control.ros import params as rp
from tmd_control.recording.bag import BagError, BagWriter
from tmd_control.runtime.rate_loop import FixedRateLoop
from tmd_control.ros.polling import PolledSubscription, io_node
from tmd_control.ros.process import run_node

NODE_NAME = "tmd_recorder"
#: topic → (message class, has a std_msgs/Header, stamped in simulated time in lockstep)
KNOWN = {
    "relative_displacement": (JointState, True, True),
    "relative_velocity": (JointState, True, True),
    "actuator_force": (WrenchStamped, True, True),
    "ground_truth": (JointState, True, True),
    "disturbance_force": (WrenchStamped, True, True),
    "/clock": (Clock, False, True),
    "design": (String, False, False),
    "/diagnostics": (DiagnosticArray, True, False),
}
LATCHED = {"design"}
SCHEMA = [
    rp.P("topics", list(KNOWN), "topics to record (of: " + ", ".join(KNOWN) + ")", read_only=True),
    rp.P("out", "", "bag directory; empty = bags/run_YYYYmmdd_HHMMSS", read_only=True),
    rp.P("time", "wall", "log_time source: wall (receive time) | sim (simulated time, lockstep)",
         read_only=True),
    rp.P("poll_rate_hz", 500.0, "how often the queues are emptied into the bag [Hz]", (1.0, 10000.0),
         read_only=True),
    rp.P("flush_period", 0.25, "finish a chunk at least this often [s] (what a crash can lose)",
         (0.01, 60.0), read_only=True),
]


def _type_name(cls) -> str:
    mod = cls.__module__.split(".")[0]
    return f"{mod}/msg/{cls.__name__}"


class RecorderNode(Node):
    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        rp.declare(self, SCHEMA)
        values = rp.collect(self, SCHEMA)
        self.sim_time = values["time"] == "sim"
        if values["time"] not in ("wall", "sim"):
            raise ValueError(f"time = {values['time']!r}: expected wall or sim")
        unknown = [t for t in values["topics"] if t not in KNOWN]
        if unknown:
            raise ValueError(f"topics {unknown} unknown; this recorder knows {list(KNOWN)}")
        out = values["out"] or os.path.join("bags", time.strftime("run_%Y%m%d_%H%M%S"))
        try:
            self.bag = BagWriter(out, flush_s=float(values["flush_period"]))
        except BagError as e:
            raise ValueError(str(e)) from None
        self.io = io_node(self)
        self.subs = []
        for topic in values["topics"]:
            cls, has_header, sim_stamped = KNOWN[topic]
            latched = topic in LATCHED
            qos = QoSProfile(depth=1 if latched else 1000, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
            sub = PolledSubscription(self.io, cls, topic, qos)
            name = sub.sub.topic_name
            try:
                self.bag.add_topic(name, _type_name(cls), latched)
            except BagError as e:
                raise ValueError(str(e)) from None
            self.subs.append((name, sub, has_header, sim_stamped, cls is Clock))
        self.clock_ns = 0
        self._matched: set[str] = set()
        self.fatal: str | None = None
        self.finished = False
        self._lock = threading.Lock()
        self.loop = FixedRateLoop(float(values["poll_rate_hz"]), self._poll, name="tmd_recorder_poll",
                                  on_error=self._failed)
        self.out = out

    def start(self) -> int:
        self.loop.start()
        self.get_logger().info(f"recording {len(self.subs)} topics to {self.out} "
                               f"({'simulated' if self.sim_time else 'receive'} time): ready")
        return 0

    def _failed(self, e: BaseException) -> None:
        self.fatal = str(e) if isinstance(e, BagError) else f"{type(e).__name__}: {e}"
        self.get_logger().error(f"recording stopped: {self.fatal}")

    def _poll(self, k: int, deadline: float) -> None:
        if k % 50 == 0:
            self._report_matches()
        with self._lock:
            for name, sub, has_header, sim_stamped, is_clock in self.subs:
                for data, info in sub.take_all():
                    self._write(name, data, info, has_header, sim_stamped, is_clock)

    def _report_matches(self) -> None:
        """Log each topic once when its first publisher is matched (tmd-run and tests wait on it)."""
        for name, sub, *_ in self.subs:
            if name not in self._matched and sub.sub.get_publisher_count() > 0:
                self._matched.add(name)
                self.get_logger().info(f"matched publisher of {name}")

    def _write(self, name, data, info, has_header, sim_stamped, is_clock) -> None:
        stamp = None
        if has_header or is_clock:
            try:
                stamp = cdr.decode_stamp(data)
            except cdr.CdrError:
                stamp = None
        if is_clock and stamp is not None:
            self.clock_ns = max(self.clock_ns, stamp)
        if self.sim_time:
            log_time = stamp if (sim_stamped and stamp is not None) else self.clock_ns
        else:
            log_time = int(info["received_timestamp"])
        publish_time = stamp if stamp is not None else int(info.get("source_timestamp") or log_time)
        self.bag.write(name, data, log_time, publish_time)

    def stop(self) -> None:
        self.loop.stop(2.0)
        if self.fatal is None:
            try:
                self._poll(0, 0.0)  # what arrived since the last poll
            except BagError as e:
                self._failed(e)
        try:
            self.bag.finish()
        except BagError as e:
            self.get_logger().error(str(e))
            self.fatal = self.fatal or str(e)
        counts = {name: t.count for name, t in self.bag.topics.items()}
        self.get_logger().info(f"bag {self.out} finished: {sum(counts.values())} messages {counts}")
        self.io.destroy_node()


def main(argv=None) -> None:
    sys.exit(run_node(RecorderNode, argv if argv is not None else sys.argv))


if __name__ == "__main__":
    main()
