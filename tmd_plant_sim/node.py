"""The simulated-plant node ``tmd_plant_sim``: the core's Rig behind the fixed topics.

realtime: a fixed-rate loop keeps physical time: step k is at t_start + k Ts on the wall
clock. Each tick integrates every period it is late by (whole steps, with the force that
was held, each step's ground truth stamped with its own time), publishes the sensors of
the newest step, takes the newest force and integrates one period; more than
``sim.max_lag`` behind, it stops with an error. The simulated drive has a command
watchdog (``actuator.command_timeout``). lockstep: publishes /clock and the sensors for step k, waits for the force
stamped for step k (or ``sim.command_timeout``, then counts a miss and holds the last
force), integrates one period. ``sim.duration`` ends the run by itself; divergence
stops it with an error instead of publishing garbage. No physics lives here.
"""
from __future__ import annotations

from tmd_control.ros.quiet_start import quiet_until_running

quiet_until_running(__name__)  # first: a Ctrl-C during the heavy imports below exits quietly

import json
import math
import sys
import threading
import time

import numpy as np
import yaml
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from tmd_control.recording import cdr
from tmd_control.ros import params as rp
from tmd_control.core.params import ParameterError, PlantParams
from tmd_control.runtime.rate_loop import FixedRateLoop, Ring
from tmd_control.ros.polling import SENSOR_QOS, PolledSubscription, io_node
from tmd_control.ros.process import run_node

from tmd_plant_sim.disturbances import make_floor, make_profile
from tmd_plant_sim.plant import DivergenceError, StepSizeError


class LagError(RuntimeError):
    """The realtime plant fell further behind physical time than sim.max_lag."""
from tmd_plant_sim.rig import ActuatorModel, Rig, SensorModel

NODE_NAME = "tmd_plant_sim"
P = rp.P
SIM = [
    P("sim.mode", "realtime", "realtime (wall clock) | lockstep (simulated time, waits for each force)",
      read_only=True),
    P("sim.rate_hz", 1000.0, "integration and sensor rate [Hz]", (1.0, 100000.0), read_only=True),
    P("sim.duration", 0.0, "stop after this simulated time [s]; 0 = run until stopped", (0.0, 1e9),
      read_only=True),
    P("sim.command_timeout", 1.0, "lockstep: wait this long [s, wall] for each force", (0.0, 60.0)),
    P("sim.wait_for_controller", 10.0, "wait this long [s, wall] for a controller to connect before "
      "step 0 (then start anyway, with a warning); 0 = start at once", (0.0, 600.0), read_only=True),
    P("sim.wait_for_recorder", False, "also wait for a recorder (a second subscriber of the sensors and "
      "one of ground_truth) before step 0, so a bag holds the run from its start", read_only=True),
    P("sim.integrator", "rk4", "rk4 | exact (linear plant only)", read_only=True),
    P("sim.substeps", 0, "integration sub-steps per period, 0 = automatic from the stiffness", (0, 100000),
      read_only=True),
    P("sim.initial_state", [0.0, 0.0, 0.0, 0.0], "initial (x1 [m], x2 [m], p1 [kg m/s], p2 [kg m/s])",
      read_only=True),
    P("sim.seed", 0, "seed of the sensor noise and of disturbances that give none", (0, 2 ** 31 - 1),
      read_only=True),
    P("disturbance.floor", "", "floor displacement z0: a YAML mapping (or list) of the disturbance "
      "library, e.g. '{type: noise, rms: 0.005, f_max: 5}'; empty = none", read_only=True),
    P("disturbance.force", "", "force F on the main mass: a YAML mapping (or list), e.g. "
      "'{type: pulse, amplitude: 20, width: 0.1, period: 5, count: 3, t0: 1}'", read_only=True),
    P("sensor.noise_position", 0.0, "sensor noise standard deviation [m]", (0.0, 1.0), read_only=True),
    P("sensor.noise_velocity", 0.0, "sensor noise standard deviation [m/s]", (0.0, 10.0), read_only=True),
    P("sensor.quantization_position", 0.0, "quantisation step [m], 0 = none", (0.0, 1.0), read_only=True),
    P("sensor.quantization_velocity", 0.0, "quantisation step [m/s], 0 = none", (0.0, 10.0), read_only=True),
    P("sensor.delay_steps", 0, "sensor delay [samples]", (0, 1000), read_only=True),
    P("actuator.force_limit", 0.0, "actuator saturation [N], 0 = none", (0.0, 1e9), read_only=True),
    P("actuator.time_constant", 0.0, "first-order lag [s], 0 = none", (0.0, 10.0), read_only=True),
    P("actuator.delay_steps", 0, "actuator delay [samples]", (0, 1000), read_only=True),
    P("actuator.command_timeout", 0.05, "the drive's command watchdog [s of plant time]: no new command for "
      "this long and the command drops to zero (a fault, in /diagnostics) until commands return; "
      "0 disables it (warned)", (0.0, 1.0), read_only=True),
    P("sim.max_lag", 0.5, "realtime: stop with an error when the plant falls this far [s] behind physical "
      "time (it catches up in whole steps below it)", (0.01, 10.0), read_only=True),
]
SCHEMA = rp.PLANT + SIM + rp.REALTIME
STATE_NAMES = ("main_mass", "tmd")
TRUTH_NAMES = ("floor", "main_mass", "tmd")


def _profile(text: str, seed: int, floor: bool):
    """Parse a disturbance parameter (YAML text) into a profile; seed fills in a missing one."""
    where = "disturbance.floor" if floor else "disturbance.force"
    if not text.strip():
        return make_profile(None)
    try:
        spec = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ParameterError(f"{where} = {text!r} is not valid YAML: {e}") from None

    def seeded(s):
        return {"seed": seed, **s} if isinstance(s, dict) else s
    spec = [seeded(s) for s in spec] if isinstance(spec, list) else seeded(spec)
    try:
        return make_floor(spec) if floor else make_profile(spec)
    except ParameterError as e:
        raise ParameterError(f"{where}: {e}") from None


def build_rig(values: dict) -> Rig:
    """A Rig from the node's flat parameter values; raises ParameterError on bad input."""
    n = rp.nested(values)
    plant = PlantParams.from_dict(n["plant"])
    sim = n["sim"]
    if sim["mode"] not in ("realtime", "lockstep"):
        raise ParameterError(f"sim.mode = {sim['mode']!r}: expected realtime or lockstep")
    x0 = list(sim["initial_state"])
    if len(x0) != 4 or not all(math.isfinite(v) for v in x0):
        raise ParameterError(f"sim.initial_state = {x0}: expected 4 finite numbers (x1, x2, p1, p2)")
    seed = int(sim["seed"])
    act = dict(n["actuator"])
    if act.get("force_limit", 0.0) == 0.0:
        act["force_limit"] = math.inf
    try:
        return Rig(plant, float(sim["rate_hz"]), _profile(n["disturbance"]["floor"], seed, True),
                   _profile(n["disturbance"]["force"], seed, False), SensorModel.from_dict(n["sensor"]),
                   ActuatorModel.from_dict(act), x0, seed, int(sim["substeps"]) or None, sim["integrator"])
    except (StepSizeError, ValueError) as e:
        raise ParameterError(str(e)) from None


def _stamp(ns: int) -> Time:
    s, n = divmod(int(ns), 1_000_000_000)
    return Time(sec=s, nanosec=n)


class PlantNode(Node):
    """Publishes sensors and ground truth, takes the actuator force, integrates the Rig."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        rp.declare(self, SCHEMA)
        values = rp.collect(self, SCHEMA)
        try:
            self.rig = build_rig(values)
        except ParameterError as e:
            raise ValueError(str(e)) from None
        self.mode = values["sim.mode"]
        self.rate = float(values["sim.rate_hz"])
        self.period_ns = int(round(1e9 / self.rate))
        self.duration = float(values["sim.duration"])
        self.steps = int(round(self.duration * self.rate)) if self.duration > 0 else None
        self.timeout = float(values["sim.command_timeout"])
        self.wait_connect = float(values["sim.wait_for_controller"])
        self.wait_recorder = bool(values["sim.wait_for_recorder"])
        self.max_lag = float(values["sim.max_lag"])
        self._k0 = None  # the loop's tick index of step 0 (realtime)
        self._origin_ns = 0  # wall-clock time of step 0 [ns] (realtime)
        self.lag = Ring(120_000)  # how late each step's sensors went out [ns] (realtime)
        self.catch_up_steps = 0  # periods integrated late, with the held force
        self.late_ticks = 0  # ticks that had to catch up
        self.fatal: str | None = None
        self.finished = False
        self.missed = 0
        self.commands = 0
        self.latency = Ring(120_000)  # two minutes at 1 kHz [ns]
        self._cv = threading.Condition()
        self._force = 0.0
        self._force_stamp = -1
        self._stop = threading.Event()
        self.pub_disp = self.create_publisher(JointState, "relative_displacement", SENSOR_QOS)
        self.pub_vel = self.create_publisher(JointState, "relative_velocity", SENSOR_QOS)
        self.pub_truth = self.create_publisher(JointState, "ground_truth", SENSOR_QOS)
        self.pub_dist = self.create_publisher(WrenchStamped, "disturbance_force", SENSOR_QOS)
        self.pub_clock = self.create_publisher(Clock, "/clock", 10) if self.mode == "lockstep" else None
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        if self.mode == "lockstep":
            self.create_subscription(WrenchStamped, "actuator_force", self._on_force, SENSOR_QOS, raw=True)
            self.io = self.poll_force = None
        else:  # the realtime loop takes the newest force itself at each tick (see tmd_control.ros.polling)
            self.io = io_node(self)
            self.poll_force = PolledSubscription(self.io, WrenchStamped, "actuator_force", SENSOR_QOS)
        self.create_timer(1.0, self._publish_diagnostics)
        self.loop = None
        self.thread = None

    # --- process life (run_node) ------------------------------------------------------------
    def interrupt(self) -> None:
        """SIGINT/SIGTERM (from run_node's handler): stop waiting and stepping."""
        self._stop.set()

    def start(self) -> int:
        self.get_logger().info(f"plant sim {self.mode} at {self.rate:g} Hz"
                               + (f" for {self.duration:g} s" if self.steps else ""))
        if self.rig.actuator.command_timeout <= 0:
            self.get_logger().warning("actuator.command_timeout = 0: the drive's command watchdog is off; "
                                      "a dead controller's last force is held for ever")
        self._wait_for_controller()
        if self._stop.is_set():
            return 0
        if self.mode == "realtime":
            self.loop = FixedRateLoop(
                self.rate, self._realtime_tick, name="tmd_plant_loop", on_error=self._failed,
                priority=int(self.get_parameter("realtime.priority").value),
                cpu=int(self.get_parameter("realtime.cpu").value),
                lock_memory=bool(self.get_parameter("realtime.lock_memory").value))
            for w in self.loop.start():
                self.get_logger().warning(w)
        else:
            self.thread = threading.Thread(target=self._lockstep_run, name="tmd_plant_lockstep", daemon=True)
            self.thread.start()
        return 0

    def stop(self) -> None:
        self._stop.set()
        with self._cv:
            self._cv.notify_all()
        if self.loop is not None:
            if not self.loop.stop(1.0):
                self.get_logger().error("plant loop thread did not stop within 1 s; waiting for it")
                self.loop.stop(5.0)
            st = {**self.loop.stats.summary(), **self._lag_summary()}
            if len(self.latency):
                lat = self.latency.last() / 1e3
                st.update(command_latency_p50_us=float(np.percentile(lat, 50)),
                          command_latency_p99_us=float(np.percentile(lat, 99)))
            self.get_logger().info("loop summary: " + json.dumps({k: round(v, 3) for k, v in st.items()}))
        if self.thread is not None:
            self.thread.join(1.5)
            if self.thread.is_alive():
                self.get_logger().error("lockstep thread did not stop within 1.5 s; waiting for it")
                self.thread.join(5.0)
        if self.io is not None:
            self.io.destroy_node()
            self.io = None
        self.get_logger().info(f"stopped at t = {self.rig.t:.3f} s after {self.rig.k} steps, "
                               f"{self.missed} missed commands")

    def _lag_summary(self, last: int | None = None) -> dict[str, float]:
        """How late the realtime plant ran: lag p99/max [µs] of the newest steps, catch-up counts."""
        if not len(self.lag):
            return {}
        lag = self.lag.last(last) / 1e3
        return {"lag_p99_us": float(np.percentile(lag, 99)), "lag_max_us": float(lag.max()),
                "catch_up_steps": float(self.catch_up_steps), "late_ticks": float(self.late_ticks)}

    def _failed(self, e: BaseException) -> None:
        self.fatal = str(e) if isinstance(e, (DivergenceError, LagError)) else f"{type(e).__name__}: {e}"
        self.get_logger().error(f"plant simulation stopped: {self.fatal}")

    # --- stepping ---------------------------------------------------------------------------
    def _publish_step(self, stamp_ns: int) -> None:
        """Publish /clock (lockstep), the sensors, ground truth and F for the current step."""
        rig = self.rig
        x1, x2, v1, v2, _ = rig.sample()
        if self.pub_clock is not None:
            self.pub_clock.publish(Clock(clock=_stamp(stamp_ns)))
        # pre-encoded CDR (tmd_control.cdr): a few µs each instead of rclpy's conversion
        self.pub_disp.publish(cdr.encode_joint_state(stamp_ns, STATE_NAMES, (x1, x2)))
        self.pub_vel.publish(cdr.encode_joint_state(stamp_ns, STATE_NAMES, (), (v1, v2)))
        self._publish_truth(stamp_ns)

    def _publish_truth(self, stamp_ns: int) -> None:
        """Ground truth and F of the current step (also for the steps a late realtime tick catches up)."""
        rig = self.rig
        g = rig.truth()
        self.pub_truth.publish(cdr.encode_joint_state(
            stamp_ns, TRUTH_NAMES, (g["z0"], g["z1"], g["z2"]), (g["v0"], g["v1"], g["v2"]),
            (0.0, rig.u_applied, 0.0)))
        self.pub_dist.publish(cdr.encode_wrench_stamped(stamp_ns, (g["F"], 0.0, 0.0), frame_id="main_mass"))

    def _realtime_tick(self, k: int, deadline: float) -> bool:
        """Physical time: catch up the periods missed, publish the newest step, integrate one period.

        Returns False after the last step (run_node then sees ``finished``).
        """
        if self._k0 is None:  # this tick is step 0: its deadline is the wall-clock origin
            self._k0 = k
            self._origin_ns = time.time_ns() - round((time.perf_counter() - deadline) * 1e9)
        behind = (k - self._k0) - self.rig.k  # periods this tick is late by
        if behind * self.rig.period > self.max_lag:
            raise LagError(f"the plant fell {behind} steps ({behind * self.rig.period:.3f} s) behind physical "
                           f"time, more than sim.max_lag = {self.max_lag:g} s: this machine cannot simulate "
                           f"the rig in real time now; stopping")
        if behind > 0:
            self.late_ticks += 1
            fresh = self._take_newest_force()  # commands that came while late: the newest is held
            for _ in range(behind):
                if self._finished():
                    return False
                self._publish_truth(self._origin_ns + self.rig.k * self.period_ns)
                self._advance(fresh)
                self.catch_up_steps += 1
        if self._finished():
            return False
        stamp = self._origin_ns + self.rig.k * self.period_ns  # the time of this step's own state
        self._publish_step(stamp)
        self.lag.append(time.time_ns() - stamp)
        self._advance(self._take_newest_force())
        return not self._finished()

    def _finished(self) -> bool:
        self.finished = self.steps is not None and self.rig.k >= self.steps
        return self.finished

    def _take_newest_force(self) -> bool:
        """realtime: take the newest actuator_force waiting, if any; True when one came."""
        before = self.commands
        raw = self.poll_force.drain()
        if raw is not None:
            self._take_force(raw, realtime=True)
        return self.commands > before

    def _advance(self, new_command: bool) -> None:
        """Integrate one period: the drive gets the held force as a new command, or none (watchdog)."""
        rig = self.rig
        tripped = rig.watchdog_tripped
        rig.advance(self._force if new_command else None)
        if rig.watchdog_tripped and not tripped:
            self.get_logger().warning(
                f"command watchdog: no actuator command for {rig.actuator.command_timeout * 1e3:g} ms of plant "
                f"time: the drive's command is zero (fault {rig.watchdog_faults})")
        elif tripped and not rig.watchdog_tripped:
            self.get_logger().info("actuator commands again: command watchdog cleared")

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
        """Wait for the peers before step 0; SIGINT (``interrupt``) ends the wait at once."""
        if self.wait_connect <= 0:
            return
        t_end = time.monotonic() + self.wait_connect
        while not self._connected() and time.monotonic() < t_end:
            if self._stop.wait(0.01):
                return
        if self._connected():
            time.sleep(0.1)  # let the other direction and other listeners match too
        else:
            self.get_logger().warning(f"no controller connected within {self.wait_connect:g} s; starting "
                                      f"anyway ({'forces will be missed' if self.mode == 'lockstep' else 'passive'})")

    def _lockstep_run(self) -> None:
        try:
            while not self._stop.is_set():
                k = self.rig.k
                if self.steps is not None and k >= self.steps:
                    self.finished = True
                    return
                stamp = k * self.period_ns
                self._publish_step(stamp)
                deadline = time.monotonic() + self.timeout
                got = True
                with self._cv:
                    while self._force_stamp != stamp and not self._stop.is_set():
                        left = deadline - time.monotonic()
                        if left <= 0:
                            self.missed += 1
                            got = False
                            self.get_logger().warning(
                                f"no force for step {k} within {self.timeout:g} s: the drive holds {self._force:g} N "
                                f"until its watchdog ({self.missed} missed)")
                            break
                        self._cv.wait(left)
                if self._stop.is_set():
                    return
                self._advance(got)
        except DivergenceError as e:
            self._failed(e)
        except Exception as e:  # report any other failure instead of dying silently
            self._failed(e)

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

    def _on_force(self, raw: bytes) -> None:
        """lockstep: the executor delivers each force; the stepping thread waits for it."""
        self._take_force(raw, realtime=False)

    def _publish_diagnostics(self) -> None:
        st = DiagnosticStatus(name=f"{NODE_NAME}: simulation", hardware_id="tmd_rig")
        values = {"mode": self.mode, "sim_time_s": self.rig.t, "steps": self.rig.k,
                  "commands": self.commands, "missed_commands": self.missed,
                  "watchdog_faults": self.rig.watchdog_faults, "watchdog_active": self.rig.watchdog_tripped,
                  **self._lag_summary(last=2000)}
        if self.loop is not None:
            try:
                values.update(self.loop.stats.summary(last=2000))
            except RuntimeError:
                pass
        if len(self.latency):
            lat = self.latency.last(2000) / 1e3
            values.update(command_latency_p50_us=float(np.percentile(lat, 50)),
                          command_latency_p99_us=float(np.percentile(lat, 99)))
        st.level = DiagnosticStatus.ERROR if self.fatal else (
            DiagnosticStatus.WARN if self.missed or self.rig.watchdog_tripped else DiagnosticStatus.OK)
        st.message = self.fatal or ("command watchdog: zero force, no commands" if self.rig.watchdog_tripped
                                    else "finished" if self.finished else "running")
        st.values = [KeyValue(key=k, value=f"{v:.6g}" if isinstance(v, float) else str(v))
                     for k, v in values.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(arr)


def main(argv=None) -> None:
    sys.exit(run_node(PlantNode, argv if argv is not None else sys.argv))


if __name__ == "__main__":
    main()
