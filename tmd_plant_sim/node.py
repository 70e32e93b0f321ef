"""The simulated-plant node ``tmd_plant_sim``: the core's Rig behind the fixed topics.

realtime: a fixed-rate loop keeps physical time: step k is at t_start + k Ts on the wall
clock. Each tick integrates every period it is late by (whole steps, with the force that
was held, each step's ground truth stamped with its own time), publishes the sensors of
the newest step, takes the newest force and integrates one period; more than
``sim.max_lag`` behind, it stops with an error. The simulated drive has a command
watchdog (``actuator.command_timeout``). lockstep: publishes /clock and the sensors for step k, waits for the force
stamped for step k (or ``sim.command_timeout``, then counts a miss and holds the last
force), integrates one period; with a recorder (its ``recorder_progress``) step k waits
until the recorder has written step k - ``sim.recorder_lag``, so the bag holds every step. ``sim.duration`` ends the run by itself; divergence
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
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from tmd_control.recording import cdr
from tmd_control.ros import params as rp
from tmd_control.core.params import ParameterError
from tmd_control.runtime.rate_loop import FixedRateLoop, PhaseTimes, Ring, renice_threads
from tmd_control.ros.ctick import plant_step_publisher, plant_step_values
from tmd_control.ros.diagnostics import diagnostic_array
from tmd_control.ros.polling import PROGRESS_QOS, SENSOR_QOS, PolledSubscription, Waiter, io_node
from tmd_control.ros.process import exit_process, run_node

from tmd_plant_sim.plant import TABLE_STEPS, DivergenceError
from tmd_plant_sim.rig import PLANT_SIM, rig_from_params

#: lockstep: a recorder whose progress stands still this long [s, wall] is taken for gone
#: (a SIGKILLed one is seen by DDS only when its lease ends, up to 20 s)
RECORDER_STALL_S = 3.0
NODE_NAME = "tmd_plant_sim"
SCHEMA = PLANT_SIM
STATE_NAMES = ("main_mass", "tmd")
#: how long a late realtime tick waits for the commands sent meanwhile (PlantNode._await_sent_commands)
CATCH_UP_DELIVERY_S = 0.02
TRUTH_NAMES = ("floor", "main_mass", "tmd")


class LagError(RuntimeError):
    """The realtime plant fell further behind physical time than sim.max_lag."""


class PlantNode(Node):
    """Publishes sensors and ground truth, takes the actuator force, integrates the Rig."""

    _c_step = None  #: realtime: the step's encode and publishes in C (tmd_control.ros.ctick), or None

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
        self.max_lag = float(values["sim.max_lag"])
        self.recorder_lag = int(values["sim.recorder_lag"])
        self._recorded_k = -1  # the newest step the recorder has written on all plant topics (lockstep)
        self._no_recorder_until = 0  # no recorder seen: look again at this step (lockstep)
        self._recorder_stalled = False  # its progress stood still RECORDER_STALL_S: not waited for
        self.recorder_waits = 0  # lockstep steps held until the recorder caught up
        self.recorder_wait_s = 0.0  # wall time they were held [s]
        self._k0 = None  # the loop's tick index of step 0 (realtime)
        self._origin_ns = 0  # wall-clock time of step 0 [ns] (realtime)
        # statistics rings: two minutes at 1 kHz for this run's mode, one sample for the other's
        realtime_n, lockstep_n = (120_000, 1) if self.mode == "realtime" else (1, 120_000)
        self.lag = Ring(realtime_n)  # how late each step's sensors went out [ns] (realtime)
        self.catch_up_steps = 0  # periods integrated late, with the held force
        self.late_ticks = 0  # ticks that had to catch up
        self.fatal: str | None = None
        self.finished = False
        self.missed = 0
        self.commands = 0
        self.latency = Ring(realtime_n)  # command latency: its stamp to its take [ns] (realtime)
        self.phases = PhaseTimes(("recorder", "publish", "wait", "advance"), window=lockstep_n)  # lockstep steps [s]
        #: where a realtime tick's time goes: catch-up (late ticks' missed periods), encode (four CDR
        #: messages), publish (four), take (the forces waiting), integrate (one RK4 period), tabulate
        #: (the next block of disturbances, once every REALTIME_TABLE_STEPS ticks, after publishing)
        self.rt_phases = PhaseTimes(("catch_up", "encode", "publish", "take", "integrate", "tabulate"),
                                    window=realtime_n)
        self._cv = threading.Condition()
        self._force = 0.0
        self._force_stamp = -1
        self._last_sent_step: int | None = None  #: realtime: the plant step the newest command was sent at
        self._stop = threading.Event()

    def _create_interfaces(self) -> None:
        """The fixed topics; the force arrives by callback (lockstep) or by polling (realtime)."""
        self.pub_disp = self.create_publisher(JointState, "relative_displacement", SENSOR_QOS)
        self.pub_vel = self.create_publisher(JointState, "relative_velocity", SENSOR_QOS)
        self.pub_truth = self.create_publisher(JointState, "ground_truth", SENSOR_QOS)
        self.pub_dist = self.create_publisher(WrenchStamped, "disturbance_force", SENSOR_QOS)
        # as deep as the others: a recorder sim.recorder_lag steps behind must not lose /clock either
        self.pub_clock = self.create_publisher(Clock, "/clock", SENSOR_QOS) if self.mode == "lockstep" else None
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        # polled, never by an executor: the realtime loop takes the newest force at each tick, the
        # lockstep thread waits for each one (see tmd_control.ros.polling)
        self.io = io_node(self)
        self.poll_force = PolledSubscription(self.io, WrenchStamped, "actuator_force", SENSOR_QOS)
        self.waiter = Waiter(self.context, [self.poll_force]) if self.mode == "lockstep" else None
        self.poll_progress = self.progress_waiter = None
        if self.mode == "lockstep" and self.recorder_lag > 0:  # realtime never waits for a recorder
            self.poll_progress = PolledSubscription(self.io, Clock, "recorder_progress", PROGRESS_QOS)
            self.progress_waiter = Waiter(self.context, [self.poll_progress])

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
        self.get_logger().info("stepping from t = 0")
        if self.mode == "realtime":
            self._c_step = plant_step_publisher(self)
            self.loop = FixedRateLoop(
                self.rate, self._realtime_tick, name="tmd_plant_loop", on_error=self._failed,
                priority=int(self.get_parameter("realtime.priority").value),
                cpu=int(self.get_parameter("realtime.cpu").value),
                lock_memory=bool(self.get_parameter("realtime.lock_memory").value))
            for w in self.loop.start():
                self.get_logger().warning(w)
            for w in renice_threads(int(self.get_parameter("realtime.helper_nice").value), ("ros_spin",), ("dds.",)):
                self.get_logger().warning(w)  # the executor and the middleware (see the function)
        else:
            self.rig.sim.table_steps = TABLE_STEPS  # no deadline per step: tabulate disturbances in blocks
            self.thread = threading.Thread(target=self._lockstep_run, name="tmd_plant_lockstep", daemon=True)
            self.thread.start()
        return 0

    def stop(self) -> None:
        self._stop.set()
        with self._cv:
            self._cv.notify_all()
        for w in (self.waiter, self.progress_waiter):
            if w is not None:
                w.wake()
        if self.loop is not None:
            if not self.loop.stop(1.0):
                self.get_logger().error("plant loop thread did not stop within 1 s; waiting for it")
                self.loop.stop(5.0)
            st = {**self.loop.stats.summary(), **self._latency_summary(), **self._lag_summary(),
                  **self.rt_phases.summary(), "watchdog_faults": self.rig.watchdog_faults}
            self.get_logger().info("loop summary: " + json.dumps({k: round(v, 3) for k, v in st.items()}))
            if self._c_step is not None and not self.loop.running:
                self._c_step.close()
                self._c_step = None
        if self.thread is not None:
            self.thread.join(1.5)
            if self.thread.is_alive():
                self.get_logger().error("lockstep thread did not stop within 1.5 s; waiting for it")
                self.thread.join(5.0)
        for w in (self.waiter, self.progress_waiter):
            if w is not None:
                w.destroy()
        self.waiter = self.progress_waiter = None
        if self.io is not None:
            self.io.destroy_node()
            self.io = None
        self.get_logger().info(f"stopped at t = {self.rig.t:.3f} s after {self.rig.k} steps, "
                               f"{self.missed} missed commands"
                               + (f", {self.recorder_waits} steps held for the recorder" if self.poll_progress else ""))

    def _latency_summary(self, last: int | None = None) -> dict[str, float]:
        """Sensor-stamp-to-force latency p50/p99 [µs] of the newest ``last`` commands (realtime)."""
        if not len(self.latency):
            return {}
        lat = self.latency.last(last) / 1e3
        return {"command_latency_p50_us": float(np.percentile(lat, 50)),
                "command_latency_p99_us": float(np.percentile(lat, 99))}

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
        for pub, data in self._encode_step(stamp_ns):
            pub.publish(data)

    def _encode_step(self, stamp_ns: int) -> list[tuple]:
        """(publisher, CDR bytes) of /clock (lockstep), the sensors, ground truth and F of the current step."""
        x1, x2, v1, v2, _ = self.rig.sample()
        # pre-encoded CDR (tmd_control.cdr): a few µs each instead of rclpy's conversion
        out = [(self.pub_disp, cdr.encode_joint_state(stamp_ns, STATE_NAMES, (x1, x2))),
               (self.pub_vel, cdr.encode_joint_state(stamp_ns, STATE_NAMES, (), (v1, v2)))]
        if self.pub_clock is not None:
            out.insert(0, (self.pub_clock, cdr.encode_clock(stamp_ns)))
        return out + self._encode_truth(stamp_ns)

    def _encode_truth(self, stamp_ns: int) -> list[tuple]:
        """(publisher, CDR bytes) of ground truth and F of the current step."""
        rig = self.rig
        g = rig.truth()
        return [(self.pub_truth, cdr.encode_joint_state(
                    stamp_ns, TRUTH_NAMES, (g["z0"], g["z1"], g["z2"]), (g["v0"], g["v1"], g["v2"]),
                    (0.0, rig.u_applied, 0.0))),
                (self.pub_dist, cdr.encode_wrench_stamped(stamp_ns, (g["F"], 0.0, 0.0), frame_id="main_mass"))]

    def _publish_truth(self, stamp_ns: int) -> None:
        """Ground truth and F of the current step (also for the steps a late realtime tick catches up)."""
        for pub, data in self._encode_truth(stamp_ns):
            pub.publish(data)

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
        clock = time.perf_counter  # the phases of the tick, for the breakdown in /diagnostics
        t0 = clock()
        arrivals = []  # (plant step it was sent at, u) of the commands sent while late, oldest first
        if behind > 0:
            self.late_ticks += 1
            arrivals = self._await_sent_commands(k - self._k0)
            for _ in range(behind):
                if self._finished():
                    return False
                self._publish_truth(self._origin_ns + self.rig.k * self.period_ns)
                u = None  # the drive gets each command at the step it was sent, as a real one would
                while arrivals and arrivals[0][0] <= self.rig.k:
                    u = arrivals.pop(0)[1]
                self._advance(u)
                self.catch_up_steps += 1
        if self._finished():
            return False
        t1 = clock()
        stamp = self._origin_ns + self.rig.k * self.period_ns  # the time of this step's own state
        if self._c_step is not None:  # encode and the four publishes in C, without the GIL
            values = plant_step_values(self.rig)
            t2 = clock()
            self._c_step.publish(stamp, values)
        else:
            messages = self._encode_step(stamp)
            t2 = clock()
            for pub, data in messages:
                pub.publish(data)
        t3 = clock()
        self.lag.append(time.time_ns() - stamp)
        arrivals += self._take_forces()
        t4 = clock()
        self._advance(arrivals[-1][1] if arrivals else None)  # the newest command for this period
        t5 = clock()
        self.rig.sim.prepare()
        self.rt_phases.add(t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, clock() - t5)
        return not self._finished()

    def _finished(self) -> bool:
        self.finished = self.steps is not None and self.rig.k >= self.steps
        return self.finished

    def _await_sent_commands(self, now_step: int) -> list[tuple[int, float]]:
        """The commands sent while the plant was late (see ``_take_forces``), once the middleware
        has delivered them: when the controller was commanding up to the stall, up to
        CATCH_UP_DELIVERY_S for one sent in the last two steps.

        After a stall of this process (its middleware threads stalled too) the loop thread,
        SCHED_FIFO, wakes before them: without the wait, the commands sent meanwhile came a
        tick after the catch-up, whose drive had then seen none and tripped its watchdog. A
        controller already silent before the stall is not waited for (no wait per late tick).
        """
        arrivals = self._take_forces()
        if self._last_sent_step is None or self._last_sent_step < self.rig.k - 2:
            return arrivals  # silent before this tick was late
        give_up = time.perf_counter() + CATCH_UP_DELIVERY_S
        while (not arrivals or arrivals[-1][0] < now_step - 2) and time.perf_counter() < give_up:
            time.sleep(0.0005)
            arrivals += self._take_forces()
        return arrivals

    def _take_forces(self) -> list[tuple[int, float]]:
        """realtime: every actuator_force waiting, oldest first, as (plant step it was sent at, u);
        refused ones (undecodable, non-finite) left out.

        The time it was sent (the middleware's source timestamp: same host, same clock) places
        each command in plant time: the physical drive gets it then, even while this process,
        its middleware threads included, is late or stopped. So a late plant's catch-up gives
        the drive every command at its step, and the watchdog counts from there: a plant that
        was late is not a controller that fell silent.
        """
        out = []
        for raw, info in self.poll_force.take_all():
            u = self._take_force(raw, realtime=True)
            if u is not None:
                sent = int(info.get("source_timestamp", 0) or info.get("received_timestamp", 0)) or time.time_ns()
                out.append(((sent - self._origin_ns) // self.period_ns, u))
                self._last_sent_step = out[-1][0]
        return out

    def _advance(self, u: float | None) -> None:
        """Integrate one period: the drive gets the command ``u``, or none (it holds the last; watchdog)."""
        rig = self.rig
        tripped = rig.watchdog_tripped
        rig.advance(u)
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
            if self.wait_recorder and self.poll_progress is not None:
                self._wait_for_progress_publisher()
        else:
            self.get_logger().warning(f"no controller connected within {self.wait_connect:g} s; starting "
                                      f"anyway ({'forces will be missed' if self.mode == 'lockstep' else 'passive'})")

    def _wait_for_progress_publisher(self, timeout: float = 2.0) -> None:
        """lockstep with a recorder: its recorder_progress must be matched before step 0, or the
        first steps would not be held for it."""
        t_end = time.monotonic() + timeout
        while self.poll_progress.sub.get_publisher_count() == 0 and time.monotonic() < t_end:
            if self._stop.wait(0.01):
                return
        if self.poll_progress.sub.get_publisher_count() == 0:
            self.get_logger().warning(f"a recorder listens but publishes no recorder_progress within {timeout:g} s "
                                      f"(not a tmd_recorder?): steps are not held for it, so under load its bag "
                                      f"may miss some")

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
                t_rec = clock()
                self._wait_for_recorder(k)
                if self._stop.is_set():
                    return
                t0 = clock()
                self.recorder_wait_s += t0 - t_rec
                self._publish_step(stamp)
                t1 = clock()
                got = self._wait_for_force(k, stamp)
                if self._stop.is_set():
                    return
                t2 = clock()
                self._advance(self._force if got else None)
                self.phases.add(t0 - t_rec, t1 - t0, t2 - t1, clock() - t2)
        except Exception as e:  # divergence or any other failure: reported, never a silent death
            self._failed(e)
        finally:
            wall = clock() - t_start
            self.get_logger().info("lockstep summary: " + json.dumps(
                {"steps": self.rig.k, "wall_s": round(wall, 3), "steps_per_s": round(self.rig.k / wall, 1),
                 "recorder_waits": self.recorder_waits, "recorder_wait_s": round(self.recorder_wait_s, 3),
                 **{k: round(v, 1) for k, v in self.phases.summary().items()}}))

    def _wait_for_recorder(self, k: int) -> None:
        """lockstep flow control: hold step k until the recorder has written step k - sim.recorder_lag
        on every plant topic (its ``recorder_progress``), so no queue (100 deep) can wrap and the bag
        holds every step whatever the load. Costs a take every ``recorder_lag`` steps; without a
        recorder it looks again every 1000 steps; a recorder that goes away is warned of, not
        waited for."""
        lag = self.recorder_lag
        if self.poll_progress is None or k - self._recorded_k <= lag or k < self._no_recorder_until:
            return
        self._take_progress()
        if self._recorder_stalled:  # taken for gone: not waited for again until it makes progress
            if self._recorded_k < 0:
                self._no_recorder_until = k + 1000
                return
            self._recorder_stalled = False
        held = False
        since, seen = time.monotonic(), self._recorded_k
        while k - self._recorded_k > lag and not self._stop.is_set():
            gone = self.poll_progress.sub.get_publisher_count() == 0
            stalled = time.monotonic() - since > RECORDER_STALL_S  # killed: DDS may take its lease (20 s) to see it
            if gone or stalled:
                if self._recorded_k >= 0:
                    why = "no recorder_progress publisher" if gone else \
                        f"no progress for {RECORDER_STALL_S:g} s; its bag will miss steps"
                    self.get_logger().warning(f"the recorder went away at step {k} ({why}): stepping on without it")
                self._recorded_k = -1
                self._no_recorder_until = k + 1000
                self._recorder_stalled = stalled and not gone
                return
            held = True
            self.progress_waiter.wait(0.1)
            self._take_progress()
            if self._recorded_k != seen:
                since, seen = time.monotonic(), self._recorded_k
        self.recorder_waits += held

    def _take_progress(self) -> None:
        """The newest recorder_progress (stamp of the newest step the recorder has written) → its step."""
        got = self.poll_progress.drain_with_time()
        if got is None:
            return
        try:
            self._recorded_k = cdr.decode_stamp(got[0]) // self.period_ns
        except cdr.CdrError as e:
            self.get_logger().error(f"undecodable recorder_progress ignored: {e}")

    def _wait_for_force(self, k: int, stamp: int) -> bool:
        """Wait for the force stamped for step k (it becomes ``_force``): True when it came, False
        after ``sim.command_timeout`` (a miss: the drive holds the last one until its watchdog)."""
        deadline = time.monotonic() + self.timeout
        while not self._stop.is_set():
            for raw, _ in self.poll_force.take_all():  # every force, in order
                self._take_force(raw, realtime=False)
            if self._force_stamp == stamp:
                return True
            left = deadline - time.monotonic()
            if left <= 0:
                self.missed += 1
                self.get_logger().warning(f"no force for step {k} within {self.timeout:g} s: the drive "
                                          f"holds {self._force:g} N until its watchdog ({self.missed} missed)")
                return False
            self.waiter.wait(min(left, 0.1))
        return False

    def _take_force(self, raw: bytes, realtime: bool) -> float | None:
        """Decode and count one actuator_force; its u, or None when refused (undecodable, non-finite)."""
        try:
            stamp, _, force, _ = cdr.decode_wrench_stamped(raw)
        except cdr.CdrError as e:
            self.get_logger().error(f"undecodable actuator_force ignored: {e}")
            return None
        u = force[0]
        if not math.isfinite(u):
            self.get_logger().error(f"non-finite actuator force {u} ignored; holding the last one")
            return None
        if realtime:
            self.latency.append(time.time_ns() - stamp)
        with self._cv:
            self._force = u
            self._force_stamp = stamp
            self.commands += 1
            self._cv.notify_all()
        return u

    def _publish_diagnostics(self) -> None:
        rig = self.rig
        values = {"mode": self.mode, "sim_time_s": rig.t, "steps": rig.k,
                  "commands": self.commands, "missed_commands": self.missed,
                  "watchdog_faults": rig.watchdog_faults, "watchdog_active": rig.watchdog_tripped}
        if self.poll_progress is not None:
            values["recorder_waits"] = self.recorder_waits
        if self.loop is not None:
            values.update(self.loop.stats.summary(last=2000))
            values.update(self.rt_phases.summary(last=2000))
        values.update(self._latency_summary(last=2000))
        values.update(self._lag_summary(last=2000))
        level = "error" if self.fatal else ("warn" if self.missed or rig.watchdog_tripped else "ok")
        message = self.fatal or ("command watchdog: no commands, zero force" if rig.watchdog_tripped
                                 else "finished" if self.finished else "running")
        self.pub_diag.publish(diagnostic_array(self, f"{NODE_NAME}: simulation", level, message, values))


def main(argv=None) -> None:
    exit_process(run_node(PlantNode, argv if argv is not None else sys.argv))


if __name__ == "__main__":
    main()
