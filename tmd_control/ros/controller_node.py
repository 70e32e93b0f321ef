"""The controller node ``tmd_controller``: a managed node around the core's law.

configure: read parameters, derive and validate the design (refused if any condition
fails, each one logged). activate: start the fixed-rate loop (realtime) or answer each
sensor pair (lockstep). Every tick publishes ``actuator_force`` stamped with the sensor
stamp; bad, stale or missing input gives zero force. Live parameter changes are applied
only when the whole new design validates. No control math lives here.
"""
from __future__ import annotations

import json
import math
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from tmd_control.ros import params as rp
from tmd_control.recording import cdr
from tmd_control.core.controller import Active, ControllerCore, Sample, active_from_params, parse_joints
from tmd_control.core.report import design_json
from tmd_control.core.schema import CONTROLLER
from tmd_control.core.frequency import log_grid
from tmd_control.core.params import ParameterError
from tmd_control.runtime.rate_loop import FixedRateLoop, PhaseTimes
from tmd_control.ros.diagnostics import controller_health, diagnostic_array
from tmd_control.ros.polling import LATCHED_QOS, SENSOR_QOS, PolledSubscription, Waiter, io_node
from tmd_control.ros.process import run_node

SCHEMA = CONTROLLER
NODE_NAME = "tmd_controller"


def sample_from_cdr(raw: bytes, received: float, field: str, reader: cdr.JointStateReader | None = None) -> Sample:
    """A JointState's bytes → Sample of its ``field`` ('position' or 'velocity'); ``reader``
    keeps the layout of the topic's previous message (one precompiled struct when it repeats)."""
    topic = "relative_displacement" if field == "position" else "relative_velocity"
    try:
        m = reader.read(raw) if reader is not None else cdr.decode_joint_state(raw)
    except cdr.CdrError as e:
        return Sample(0, received, error=f"{topic}: undecodable message ({e})")
    return parse_joints(m.stamp_ns, received, m.name, getattr(m, field), f"{topic}.{field}")


class ControllerNode(LifecycleNode):
    """Managed node: derive/validate at configure, run at activate, zero force when stopping."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        rp.declare(self, rp.NODE)
        self.allow_runtime = bool(self.get_parameter("tuning.allow_runtime").value)
        rp.declare(self, SCHEMA, frozen=not self.allow_runtime)
        rp.refuse_undeclared(self)
        self.mode = self.get_parameter("control.mode").value
        self.core: ControllerCore | None = None
        self.loop: FixedRateLoop | None = None
        self.active_flag = False
        self.fatal: str | None = None
        self.last_lockstep_stamp = -1
        self.pub_force = self.pub_design = self.pub_diag = None
        self.subs = []
        self.io = self.poll_disp = self.poll_vel = None
        self.waiter = self.lockstep_thread = None
        self._lockstep_stop = threading.Event()
        self.diag_timer = None
        self.t_activated = 0.0
        self._pub_lock = threading.Lock()
        self._lockstep_lock = threading.Lock()
        self._last_warn = -1e9
        #: where a realtime tick's time goes: take (both drains), decode (CDR → samples), law
        #: (the core's tick), encode (the force's CDR), publish; p50/p99 in /diagnostics
        self.phases = PhaseTimes(("take", "decode", "law", "encode", "publish"))
        self._read_disp, self._read_vel = cdr.JointStateReader(), cdr.JointStateReader()
        self.add_on_set_parameters_callback(self._on_set_parameters)

    # --- lifecycle -------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.mode not in ("realtime", "lockstep"):
            self.get_logger().error(f"control.mode = {self.mode!r}: expected realtime or lockstep")
            return TransitionCallbackReturn.FAILURE
        try:
            active = active_from_params(rp.collect(self, SCHEMA))
        except ParameterError as e:
            for part in str(e).split("; "):
                self.get_logger().error(part)
            return TransitionCallbackReturn.FAILURE
        self.core = ControllerCore(active)
        self._create_interfaces()
        self._publish_design()
        self._log_design(active)
        return TransitionCallbackReturn.SUCCESS

    def _create_interfaces(self) -> None:
        """Publishers, the sensor inputs of the mode (polled in realtime, callbacks in lockstep), diagnostics."""
        self.pub_force = self.create_publisher(WrenchStamped, "actuator_force", SENSOR_QOS)
        self.pub_design = self.create_publisher(String, "design", LATCHED_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        # the realtime loop polls the sensors itself at each tick (see tmd_control.ros.polling)
        self.io = io_node(self)
        self.poll_disp = PolledSubscription(self.io, JointState, "relative_displacement", SENSOR_QOS)
        self.poll_vel = PolledSubscription(self.io, JointState, "relative_velocity", SENSOR_QOS)
        if self.mode == "lockstep":  # answer each sensor pair as it arrives: a thread waits on both
            # (one rcl wait set; an executor callback per message capped lockstep near 750 steps/s)
            self.waiter = Waiter(self.context, [self.poll_disp, self.poll_vel])
            self._lockstep_stop.clear()
            self.lockstep_thread = threading.Thread(target=self._lockstep_inputs, name="tmd_control_lockstep",
                                                    daemon=True)
            self.lockstep_thread.start()
        self.diag_timer = self.create_timer(1.0, self._publish_diagnostics)

    def _log_design(self, active: Active) -> None:
        d = active.design
        self.get_logger().info(
            f"design valid: r1={d.params.r1:g} r2={d.params.r2:g} c1a={d.params.c1a:g}, "
            f"{d.control.rate_hz:g} Hz, spectral radius {d.sampled.spectral_radius:.6f}, "
            f"largest stable delay {d.sampled.max_stable_delay_steps}, law {d.control.law}, mode {self.mode}")

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.t_activated = time.monotonic()
        if self.mode == "realtime":
            rate = float(self.get_parameter("control.rate_hz").value)
            self.loop = FixedRateLoop(
                rate, self._tick, priority=int(self.get_parameter("realtime.priority").value),
                cpu=int(self.get_parameter("realtime.cpu").value),
                lock_memory=bool(self.get_parameter("realtime.lock_memory").value),
                name="tmd_control_loop", on_error=self._loop_failed)
            for w in self.loop.start():
                self.get_logger().warning(w)
        self.active_flag = True
        if self.mode == "lockstep":
            self._lockstep()  # a pair that arrived between configure and activate is answered now
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.stop_and_zero()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._destroy_interfaces()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.stop_and_zero()
        self._stop_lockstep_inputs()
        return TransitionCallbackReturn.SUCCESS

    def _stop_lockstep_inputs(self) -> None:
        if self.lockstep_thread is not None:
            self._lockstep_stop.set()
            self.waiter.wake()
            self.lockstep_thread.join(2.0)
            self.lockstep_thread = None
            self.waiter.destroy()
            self.waiter = None

    def destroy_node(self):
        self._stop_lockstep_inputs()  # its wait set must not outlive the node's entities
        return super().destroy_node()

    def _destroy_interfaces(self) -> None:
        self._stop_lockstep_inputs()
        for s in self.subs:
            self.destroy_subscription(s)
        self.subs = []
        if self.io is not None:
            self.io.destroy_node()
            self.io = None
        if self.diag_timer is not None:
            self.destroy_timer(self.diag_timer)
            self.diag_timer = None
        for name in ("pub_force", "pub_design", "pub_diag"):
            pub = getattr(self, name)
            if pub is not None:
                self.destroy_publisher(pub)
                setattr(self, name, None)
        self.core = None

    def stop_and_zero(self) -> None:
        """Stop the loop, then publish zero force once (the passive TMD)."""
        self.active_flag = False
        if self.loop is not None:
            if not self.loop.stop(1.0):
                self.get_logger().error("control loop thread did not stop within 1 s")
            summary = {k: round(v, 3) for k, v in {**self.loop.stats.summary(), **self.phases.summary()}.items()}
            if self.core is not None:
                c = self.core.counters
                summary.update(stale_input=c.stale, bad_input=c.bad, missing_input=c.missing,
                               saturated=c.saturated)
            self.get_logger().info("loop summary: " + json.dumps(summary))
            self.loop = None
        if self.pub_force is not None and self.context.ok():
            # lockstep: stamped in simulated time, just after the last step answered
            stamp = self.last_lockstep_stamp + 1 if self.mode == "lockstep" and self.last_lockstep_stamp >= 0 \
                else time.time_ns()
            self._publish_force(0.0, stamp)

    # --- the loop ----------------------------------------------------------------------------
    def _tick(self, k: int, deadline: float) -> None:
        core = self.core
        if core is None:
            return
        clock = time.perf_counter  # the phases of the tick, for the breakdown in /diagnostics
        t0 = clock()
        now = time.monotonic()
        raw_d, raw_v = self.poll_disp.drain(), self.poll_vel.drain()
        t1 = clock()
        if raw_d is not None:
            core.put_disp(sample_from_cdr(raw_d, now, "position", self._read_disp))
        if raw_v is not None:
            core.put_vel(sample_from_cdr(raw_v, now, "velocity", self._read_vel))
        t2 = clock()
        u, stamp, status = core.tick(now)
        t3 = clock()
        data = self._encode_force(u, stamp if stamp is not None else time.time_ns())
        t4 = clock()
        self._send_force(data)
        t5 = clock()
        self.phases.add(t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)
        if status not in ("ok", "saturated"):
            self._warn_zero(status)

    def _warn_zero(self, status: str) -> None:
        # throttled here: rclpy's own throttle still inspects the caller's frame (file system
        # calls) on every call, far too slow for a 1 kHz loop
        now = time.monotonic()
        if now - self._last_warn >= 1.0:
            self._last_warn = now
            self.get_logger().warning(f"zero force: {status} input ({self.core.counters.last_problem})")

    def _loop_failed(self, e: BaseException) -> None:
        self.fatal = f"control loop failed: {type(e).__name__}: {e}"
        self.get_logger().error(self.fatal)

    def _publish_force(self, u: float, stamp: int) -> None:
        self._send_force(self._encode_force(u, stamp))

    @staticmethod
    def _encode_force(u: float, stamp: int) -> bytes:
        if not math.isfinite(u):  # the core never returns one; this is the last guard
            u = 0.0
        return cdr.encode_wrench_stamped(stamp, (float(u), 0.0, 0.0), frame_id="main_mass")

    def _send_force(self, data: bytes) -> None:
        with self._pub_lock:
            if self.pub_force is not None:
                self.pub_force.publish(data)

    def _lockstep_inputs(self) -> None:
        """lockstep: take each sensor message as it arrives (in order) and answer each new pair."""
        try:
            while not self._lockstep_stop.is_set():
                core = self.core
                got = False
                for raw, _ in self.poll_disp.take_all():
                    core.put_disp(sample_from_cdr(raw, time.monotonic(), "position", self._read_disp))
                    got = True
                for raw, _ in self.poll_vel.take_all():
                    core.put_vel(sample_from_cdr(raw, time.monotonic(), "velocity", self._read_vel))
                    got = True
                if got:
                    self._lockstep()
                else:
                    self.waiter.wait(0.1)
        except Exception as e:  # noqa: BLE001 - reported, never a silent death
            if not self._lockstep_stop.is_set():
                self._loop_failed(e)

    def _lockstep(self) -> None:
        """Lockstep: one force per new displacement/velocity pair with equal stamps."""
        core = self.core
        with self._lockstep_lock:  # the executor's callbacks and on_activate both answer
            if self.mode != "lockstep" or not self.active_flag or core.disp is None or core.vel is None:
                return
            s = core.disp.stamp_ns
            if s != core.vel.stamp_ns or s <= self.last_lockstep_stamp:
                return
            self.last_lockstep_stamp = s
            u, _, status = core.tick(time.monotonic())
        self._publish_force(u, s)
        if status not in ("ok", "saturated"):
            self._warn_zero(status)

    # --- live tuning -------------------------------------------------------------------------
    def _on_set_parameters(self, params) -> SetParametersResult:
        names = {p.name for p in params}
        tunable = {p.name for p in SCHEMA if p.tunable}
        if not self.allow_runtime and names & tunable:
            return SetParametersResult(successful=False, reason=(
                f"tuning.allow_runtime is false: {sorted(names & tunable)} cannot change at run time"))
        if self.core is None:
            return SetParametersResult(successful=True)  # validated at configure
        values = rp.collect(self, SCHEMA)
        values.update({p.name: p.value for p in params if p.name in values})
        try:
            active = active_from_params(values)
        except ParameterError as e:
            self.get_logger().warning(f"parameter change rejected, old gains kept: {e}")
            return SetParametersResult(successful=False, reason=str(e))
        self.core.swap(active)
        self.get_logger().info(f"parameter change accepted: {sorted(names)}")
        self._publish_design(active)
        return SetParametersResult(successful=True)

    def _publish_design(self, active: Active | None = None) -> None:
        active = active or self.core.active
        if self.pub_design is not None:
            self.pub_design.publish(String(data=json.dumps(design_json(active.design, log_grid(points=100)))))

    # --- diagnostics -------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        if self.pub_diag is None or self.core is None:
            return
        c = self.core.counters
        values = {"state": "active" if self.active_flag else "inactive", "mode": self.mode,
                  "ok_ticks": c.ok, "saturated": c.saturated, "stale_input": c.stale,
                  "missing_input": c.missing, "bad_input": c.bad, "stamp_skew": c.skew,
                  "last_problem": c.last_problem}
        if self.loop is not None:
            values.update(self.loop.stats.summary(last=2000))
            values.update(self.phases.summary(last=2000))
        level, message = controller_health(self.fatal, self.active_flag, c)
        self.pub_diag.publish(diagnostic_array(self, f"{NODE_NAME}: control loop", level, message, values))


class _Controller(ControllerNode):
    """The process's node: autostart through the lifecycle, stop with zero force."""

    def start(self) -> int:
        if not self.get_parameter("autostart").value:
            self.get_logger().info("autostart false: waiting for lifecycle transitions")
            return 0
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            self.get_logger().error("configuration failed: the controller will not run an invalid design")
            return 1
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            self.get_logger().error("activation failed")
            return 1
        return 0

    def stop(self) -> None:
        self.stop_and_zero()
        self._stop_lockstep_inputs()  # before rclpy tears the wait set's entities down


def main(argv=None) -> None:
    sys.exit(run_node(_Controller, argv if argv is not None else sys.argv))


if __name__ == "__main__":
    main()
