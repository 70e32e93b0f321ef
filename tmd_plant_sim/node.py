"""The simulated-plant node ``tmd_plant_sim``: the core's Rig behind the fixed topics.

realtime: a fixed-rate loop publishes the sensors, holds the newest force, integrates
one period. lockstep: publishes /clock and the sensors for step k, waits for the force
stamped for step k (or ``sim.command_timeout``, then counts a miss and holds the last
force), integrates one period. ``sim.duration`` ends the run by itself; divergence
stops it with an error instead of publishing garbage. No physics lives here.
"""
from __future__ import annotations

import json
import math
import sys
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from tmd_control.recording import cdr
from tmd_control.ros import params as rp
from tmd_control.core.params import ParameterError
from tmd_control.runtime.rate_loop import FixedRateLoop, PhaseTimes, Ring
from tmd_control.ros.diagnostics import diagnostic_array
from tmd_control.ros.polling import SENSOR_QOS, PolledSubscription, Waiter, io_node
from tmd_control.ros.process import run_node

from tmd_plant_sim.plant import TABLE_STEPS, DivergenceError
from tmd_plant_sim.rig import PLANT_SIM, rig_from_params

NODE_NAME = "tmd_plant_sim"
SCHEMA = PLANT_SIM
STATE_NAMES = ("main_mass", "tmd")
TRUTH_NAMES = ("floor", "main_mass", "tmd")


class PlantNode(Node):
    """Publishes sensors and ground truth, takes the actuator force, integrates the Rig."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        rp.declare(self, SCHEMA)
        rp.refuse_undeclared(self)
        values = rp.collect(self, SCHEMA)
        try:
            self.rig = rig_from_params(values)
        except ParameterError as e:
            raise ValueError(str(e)) from None
        self._read_settings(values)
        self._create_interfaces()
        self.create_timer(1.0, self._publish_diagnostics)
        self.loop = None
        self.thread = None

    def _read_settings(self, values: dict) -> None:
        """The run's settings and counters (the Rig holds the physics)."""
        self.mode = values["sim.mode"]
        self.rate = float(values["sim.rate_hz"])
        self.period_ns = int(round(1e9 / self.rate))
        self.duration = float(values["sim.duration"])
        self.steps = int(round(self.duration * self.rate)) if self.duration > 0 else None
        self.timeout = float(values["sim.command_timeout"])
        self.wait_connect = float(values["sim.wait_for_controller"])
        self.wait_recorder = bool(values["sim.wait_for_recorder"])
        self.fatal: str | None = None
        self.finished = False
        self.missed = 0
        self.commands = 0
        self.latency = Ring(120_000)  # two minutes at 1 kHz [ns]
        self.phases = PhaseTimes(("publish", "wait", "advance"), window=120_000)  # lockstep steps [s]
        self._cv = threading.Condition()
        self._force = 0.0
        self._force_stamp = -1
        self._stop = threading.Event()

    def _create_interfaces(self) -> None:
        """The fixed topics; the force arrives by callback (lockstep) or by polling (realtime)."""
        self.pub_disp = self.create_publisher(JointState, "relative_displacement", SENSOR_QOS)
        self.pub_vel = self.create_publisher(JointState, "relative_velocity", SENSOR_QOS)
        self.pub_truth = self.create_publisher(JointState, "ground_truth", SENSOR_QOS)
        self.pub_dist = self.create_publisher(WrenchStamped, "disturbance_force", SENSOR_QOS)
        self.pub_clock = self.create_publisher(Clock, "/clock", 10) if self.mode == "lockstep" else None
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        # polled, never by an executor: the realtime loop takes the newest force at each tick, the
        # lockstep thread waits for each one (see tmd_control.ros.polling)
        self.io = io_node(self)
        self.poll_force = PolledSubscription(self.io, WrenchStamped, "actuator_force", SENSOR_QOS)
        self.waiter = Waiter(self.context, [self.poll_force]) if self.mode == "lockstep" else None

    # --- process life (run_node) ------------------------------------------------------------
    def start(self) -> int:
        self.get_logger().info(f"plant sim {self.mode} at {self.rate:g} Hz"
                               + (f" for {self.duration:g} s" if self.steps else ""))
        self._wait_for_controller()
        if self.mode == "realtime":
            self.loop = FixedRateLoop(
                self.rate, self._realtime_tick, name="tmd_plant_loop", on_error=self._failed,
                priority=int(self.get_parameter("realtime.priority").value),
                cpu=int(self.get_parameter("realtime.cpu").value),
                lock_memory=bool(self.get_parameter("realtime.lock_memory").value))
            for w in self.loop.start():
                self.get_logger().warning(w)
        else:
            self.rig.sim.table_steps = TABLE_STEPS  # no deadline per step: tabulate disturbances in blocks
            self.thread = threading.Thread(target=self._lockstep_run, name="tmd_plant_lockstep", daemon=True)
            self.thread.start()
        return 0

    def stop(self) -> None:
        self._stop.set()
        with self._cv:
            self._cv.notify_all()
        if self.waiter is not None:
            self.waiter.wake()
        if self.loop is not None:
            self.loop.stop(1.0)
            st = {**self.loop.stats.summary(), **self._latency_summary()}
            self.get_logger().info("loop summary: " + json.dumps({k: round(v, 3) for k, v in st.items()}))
        if self.thread is not None:
            self.thread.join(1.5)
        if self.waiter is not None:
            self.waiter.destroy()
            self.waiter = None
        if self.io is not None:
            self.io.destroy_node()
            self.io = None
        self.get_logger().info(f"stopped at t = {self.rig.t:.3f} s after {self.rig.k} steps, "
                               f"{self.missed} missed commands")

    def _latency_summary(self, last: int | None = None) -> dict[str, float]:
        """Sensor-stamp-to-force latency p50/p99 [µs] of the newest ``last`` commands (realtime)."""
        if not len(self.latency):
            return {}
        lat = self.latency.last(last) / 1e3
        return {"command_latency_p50_us": float(np.percentile(lat, 50)),
                "command_latency_p99_us": float(np.percentile(lat, 99))}

    def _failed(self, e: BaseException) -> None:
        self.fatal = f"{type(e).__name__}: {e}" if not isinstance(e, DivergenceError) else str(e)
        self.get_logger().error(f"plant simulation stopped: {self.fatal}")

    # --- stepping ---------------------------------------------------------------------------
    def _publish_step(self, stamp_ns: int) -> None:
        """Publish /clock (lockstep), the sensors, ground truth and F for the current step."""
        rig = self.rig
        x1, x2, v1, v2, _ = rig.sample()
        g = rig.truth()
        if self.pub_clock is not None:
            self.pub_clock.publish(cdr.encode_clock(stamp_ns))
        # pre-encoded CDR (tmd_control.cdr): a few µs each instead of rclpy's conversion
        self.pub_disp.publish(cdr.encode_joint_state(stamp_ns, STATE_NAMES, (x1, x2)))
        self.pub_vel.publish(cdr.encode_joint_state(stamp_ns, STATE_NAMES, (), (v1, v2)))
        self.pub_truth.publish(cdr.encode_joint_state(
            stamp_ns, TRUTH_NAMES, (g["z0"], g["z1"], g["z2"]), (g["v0"], g["v1"], g["v2"]),
            (0.0, rig.u_applied, 0.0)))
        self.pub_dist.publish(cdr.encode_wrench_stamped(stamp_ns, (g["F"], 0.0, 0.0), frame_id="main_mass"))

    def _realtime_tick(self, k: int, deadline: float) -> bool:
        """One step; returns False after the last one (run_node then sees ``finished``)."""
        self._publish_step(time.time_ns())
        raw = self.poll_force.drain()
        if raw is not None:
            self._take_force(raw, realtime=True)
        self.rig.advance(self._force)
        self.finished = self.steps is not None and self.rig.k >= self.steps
        return not self.finished

    def _connected(self) -> bool:
        if self.poll_force is not None:  # realtime: our own polled subscription must be matched
            force_pub = self.poll_force.sub.get_publisher_count() > 0
        else:
            force_pub = self.count_publishers("actuator_force") > 0
        readers = 2 if self.wait_recorder else 1
        recorder = self.pub_truth.get_subscription_count() > 0 if self.wait_recorder else True
        return (self.pub_disp.get_subscription_count() >= readers and self.pub_vel.get_subscription_count() >= readers
                and force_pub and recorder)

    def _wait_for_controller(self) -> None:
        if self.wait_connect <= 0:
            return
        t_end = time.monotonic() + self.wait_connect
        while not self._connected() and time.monotonic() < t_end:
            time.sleep(0.01)
        if self._connected():
            time.sleep(0.1)  # let the other direction and other listeners match too
        else:
            self.get_logger().warning(f"no controller connected within {self.wait_connect:g} s; starting "
                                      f"anyway ({'forces will be missed' if self.mode == 'lockstep' else 'passive'})")

    def _lockstep_run(self) -> None:
        clock = time.perf_counter  # where a step's wall time goes: publish, wait for the force, advance
        t_start = clock()
        try:
            while not self._stop.is_set():
                k = self.rig.k
                if self.steps is not None and k >= self.steps:
                    self.finished = True
                    return
                stamp = k * self.period_ns
                t0 = clock()
                self._publish_step(stamp)
                t1 = clock()
                u = self._wait_for_force(k, stamp)
                if self._stop.is_set():
                    return
                t2 = clock()
                self.rig.advance(u)
                self.phases.add(t1 - t0, t2 - t1, clock() - t2)
        except Exception as e:  # divergence or any other failure: reported, never a silent death
            self._failed(e)
        finally:
            wall = clock() - t_start
            self.get_logger().info("lockstep summary: " + json.dumps(
                {"steps": self.rig.k, "wall_s": round(wall, 3), "steps_per_s": round(self.rig.k / wall, 1),
                 **{k: round(v, 1) for k, v in self.phases.summary().items()}}))

    def _wait_for_force(self, k: int, stamp: int) -> float:
        """The force stamped for step k, or after ``sim.command_timeout`` the last one (a miss)."""
        deadline = time.monotonic() + self.timeout
        while not self._stop.is_set():
            for raw, _ in self.poll_force.take_all():  # every force, in order
                self._take_force(raw, realtime=False)
            if self._force_stamp == stamp:
                break
            left = deadline - time.monotonic()
            if left <= 0:
                self.missed += 1
                self.get_logger().warning(f"no force for step {k} within {self.timeout:g} s: holding "
                                          f"{self._force:g} N ({self.missed} missed)")
                break
            self.waiter.wait(min(left, 0.1))
        return self._force

    def _take_force(self, raw: bytes, realtime: bool) -> None:
        try:
            stamp, _, force, _ = cdr.decode_wrench_stamped(raw)
        except cdr.CdrError as e:
            self.get_logger().error(f"undecodable actuator_force ignored: {e}")
            return
        u = force[0]
        if not math.isfinite(u):
            self.get_logger().error(f"non-finite actuator force {u} ignored; holding the last one")
            return
        if realtime:
            self.latency.append(time.time_ns() - stamp)
        with self._cv:
            self._force = u
            self._force_stamp = stamp
            self.commands += 1
            self._cv.notify_all()

    def _publish_diagnostics(self) -> None:
        values = {"mode": self.mode, "sim_time_s": self.rig.t, "steps": self.rig.k,
                  "commands": self.commands, "missed_commands": self.missed}
        if self.loop is not None:
            values.update(self.loop.stats.summary(last=2000))
        values.update(self._latency_summary(last=2000))
        level = "error" if self.fatal else ("warn" if self.missed else "ok")
        message = self.fatal or ("finished" if self.finished else "running")
        self.pub_diag.publish(diagnostic_array(self, f"{NODE_NAME}: simulation", level, message, values))


def main(argv=None) -> None:
    sys.exit(run_node(PlantNode, argv if argv is not None else sys.argv))


if __name__ == "__main__":
    main()
