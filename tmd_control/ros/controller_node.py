"""The controller node ``tmd_controller``: a managed node around the core's law.

configure: read parameters, derive and validate the design (refused if any condition
fails, each one logged). activate: start the fixed-rate loop (realtime) or answer each
sensor pair (lockstep). Every tick publishes ``actuator_force`` stamped with the sensor
stamp; bad, stale or missing input gives zero force (the time base and the input checks
are the core's: tmd_control.core.controller). Live parameter changes are derived and
validated in a worker process (the loop never waits on them) and applied only when the
whole new design validates; the ``design`` topic's report of the newest one follows from
a second worker; safety limits are read-only unless ``safety.allow_runtime``.
The final zero force when stopping is the last command this node publishes. No control
math lives here.
"""
from __future__ import annotations

from tmd_control.ros.quiet_start import quiet_until_running

quiet_until_running(__name__)  # first: a Ctrl-C during the heavy imports below exits quietly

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
from tmd_control.core.controller import (MAX_MESSAGE_BYTES, Active, ControllerCore, Sample, active_from_params,
                                         derive_for_tuning, design_topic_text, parse_joints)
from tmd_control.core.schema import CONTROLLER
from tmd_control.core.law import make_law
from tmd_control.core.params import ParameterError
from tmd_control.runtime.design_worker import DesignWorker, WorkerError
from tmd_control.runtime.rate_loop import FixedRateLoop, PhaseTimes, renice_threads
from tmd_control.ros.ctick import start_bench_gil_hog, start_c_tick
from tmd_control.ros.diagnostics import controller_health, diagnostic_array
from tmd_control.ros.polling import LATCHED_QOS, SENSOR_QOS, PolledSubscription, Waiter, io_node
from tmd_control.ros.process import Interrupted, exit_process, run_node, stop_mark

SCHEMA = CONTROLLER
NODE_NAME = "tmd_controller"
#: the threads the loop waits for when they hold the GIL: the executor (tmd_control.ros.process),
#: diagnostics, design reports (realtime.helper_nice)
HELPER_THREADS = ("ros_spin", "tmd_control_diag", "tmd_control_report")


def sample_from_cdr(raw: bytes, received_ns: int, field: str, reader: cdr.JointStateReader | None = None) -> Sample:
    """A JointState's bytes → Sample of its ``field`` ('position' or 'velocity'); ``reader``
    keeps the layout of the topic's previous message (one precompiled struct when it repeats).

    A message longer than a two-joint JointState can be is refused unread, so a huge one
    costs the loop a length check, not a decode.
    """
    topic = "relative_displacement" if field == "position" else "relative_velocity"
    if len(raw) > MAX_MESSAGE_BYTES:
        return Sample(0, received_ns, error=f"{topic}: {len(raw)}-byte message refused unread "
                                            f"(a 2-joint JointState is under {MAX_MESSAGE_BYTES} bytes)")
    try:
        m = reader.read(raw) if reader is not None else cdr.decode_joint_state(raw)
    except cdr.CdrError as e:
        return Sample(0, received_ns, error=f"{topic}: undecodable message ({e})")
    return parse_joints(m.stamp_ns, received_ns, m.name, getattr(m, field), f"{topic}.{field}")


class ControllerNode(LifecycleNode):
    """Managed node: derive/validate at configure, run at activate, zero force when stopping."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        rp.declare(self, rp.NODE)
        self.allow_runtime = bool(self.get_parameter("tuning.allow_runtime").value)
        self.allow_safety = bool(self.get_parameter("safety.allow_runtime").value)
        self.min_interval = float(self.get_parameter("tuning.min_interval").value)
        self._last_change = -1e9
        rp.declare(self, SCHEMA, frozen=not self.allow_runtime, safety_frozen=not self.allow_safety)
        rp.refuse_undeclared(self)
        self.worker: DesignWorker | None = None  # live tuning's derivation, in its own process
        self.reporter: DesignWorker | None = None  # the design topic's report of a tuned design, in another
        self._report_cond = threading.Condition()
        self._report_next = None  # the newest tuned Design whose report is still to be published
        self.report_thread = None
        self._report_stop = False
        self.tuning = {"accepted": 0, "refused": 0, "worker_errors": 0}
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
        self._lockstep_lock = threading.Lock()  # lockstep: one answer at a time, none after the final zero
        self._closed = False  # set with the final zero force: nothing is published after it
        self._last_warn = -1e9
        self._last_tuning_log, self._tuning_unlogged = -1e9, 0
        self._values: dict = {}
        #: where a realtime tick's time goes: take (both drains), decode (CDR → samples), law
        #: (the core's tick), encode (the force's CDR), publish; p50/p99 in /diagnostics
        self.phases = PhaseTimes(("take", "decode", "law", "encode", "publish"))
        self._read_disp, self._read_vel = cdr.JointStateReader(), cdr.JointStateReader()
        self.add_pre_set_parameters_callback(self._rate_limit)
        self.add_on_set_parameters_callback(self._on_set_parameters)

    # --- lifecycle -------------------------------------------------------------------------
    _interruptible = False  #: deriving in the main thread: interrupt() may raise Interrupted

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.mode not in ("realtime", "lockstep"):
            self.get_logger().error(f"control.mode = {self.mode!r}: expected realtime or lockstep")
            return TransitionCallbackReturn.FAILURE
        self._values = rp.collect(self, SCHEMA)  # kept up to date by live tuning
        # pure computation (derivation and certificates: 0.4 s idle, seconds on a loaded machine):
        # in the main thread a SIGINT abandons it at once (run_node's handler raises Interrupted
        # here through interrupt()); nothing else in configure may be interrupted half way
        self._interruptible = threading.current_thread() is threading.main_thread()
        try:
            active = active_from_params(self._values)
            design_text = design_topic_text(active.design)  # the design topic's report (~30-100 ms)
        except ParameterError as e:
            for part in str(e).split("; "):
                self.get_logger().error(part)
            return TransitionCallbackReturn.FAILURE
        except Interrupted:
            return TransitionCallbackReturn.FAILURE
        finally:
            self._interruptible = False
        self.core = ControllerCore(active)
        if self.allow_runtime and self.worker is None:
            self.worker = DesignWorker(derive_for_tuning)  # the reporter starts with the first tuned design
        self._create_interfaces(design_text)
        self._log_design(active)
        return TransitionCallbackReturn.SUCCESS

    def _create_interfaces(self, design_text: str) -> None:
        """Publishers, the sensor inputs of the mode (polled in realtime, callbacks in lockstep), diagnostics."""
        self.pub_force = self.create_publisher(WrenchStamped, "actuator_force", SENSOR_QOS)
        self.pub_design = self.create_publisher(String, "design", LATCHED_QOS)
        self.pub_design.publish(String(data=design_text))  # before the sensor subscriptions: a lockstep
        # plant starts when they match
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        # polled, never by an executor: the realtime loop takes the newest sensors at each tick; in
        # lockstep a thread waits on both (one rcl wait set; an executor callback per message
        # capped lockstep near 750 steps/s) and answers each pair (see tmd_control.ros.polling)
        self.io = io_node(self)
        self.poll_disp = PolledSubscription(self.io, JointState, "relative_displacement", SENSOR_QOS)
        self.poll_vel = PolledSubscription(self.io, JointState, "relative_velocity", SENSOR_QOS)
        if self.mode == "lockstep":
            self.waiter = Waiter(self.context, [self.poll_disp, self.poll_vel])
            self._lockstep_stop.clear()
            self.lockstep_thread = threading.Thread(target=self._lockstep_inputs, name="tmd_control_lockstep",
                                                    daemon=True)
            self.lockstep_thread.start()
        # its own thread, not an executor timer: a live-tuning request blocks the executor while
        # the worker derives (up to ~0.2 s on a loaded machine); /diagnostics must go on
        self._diag_stop = threading.Event()
        self.diag_timer = threading.Thread(target=self._diagnostics_thread, name="tmd_control_diag", daemon=True)
        self.diag_timer.start()
        self._report_stop = False
        self.report_thread = threading.Thread(target=self._report_thread, name="tmd_control_report", daemon=True)
        self.report_thread.start()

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
            self.loop = start_c_tick(self, rate)  # the C tick where built and the law allows (else None)
            if self.loop is None:
                self.loop = FixedRateLoop(
                    rate, self._tick, priority=int(self.get_parameter("realtime.priority").value),
                    cpu=int(self.get_parameter("realtime.cpu").value),
                    lock_memory=bool(self.get_parameter("realtime.lock_memory").value),
                    name="tmd_control_loop", on_error=self._loop_failed)
                for w in self.loop.start():
                    self.get_logger().warning(w)
            for w in renice_threads(int(self.get_parameter("realtime.helper_nice").value), HELPER_THREADS, ("dds.",)):
                self.get_logger().warning(w)
            start_bench_gil_hog(self)  # a benchmark's option (TMD_BENCH_GIL_HOG_MS), else nothing
        self._closed = False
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
        """Destroy every entity now, not when the garbage collector frees this object: the hidden io
        node's sensor subscriptions and rclpy's lifecycle state machine (its 5 services, the
        transition_event publisher and the node itself) stayed on the ROS graph until then."""
        self.stop_and_zero()  # the loop polls the io node: stopped first
        self._destroy_interfaces()  # lockstep wait set, threads, io node, publishers
        self.close_worker()
        super().destroy_node()
        self._state_machine.destroy_when_not_in_use()  # rclpy's LifecycleNode.destroy_node leaves it

    def _stop_diagnostics(self) -> None:
        """Stop the diagnostics and design-report threads (before their publishers go)."""
        if self.diag_timer is not None:
            self._diag_stop.set()
            self.diag_timer.join(2.0)
            self.diag_timer = None
        if self.report_thread is not None:
            with self._report_cond:
                self._report_stop = True
                self._report_cond.notify()
            self.report_thread.join(2.0)
            self.report_thread = None

    def close_worker(self) -> None:
        """Stop the design and report worker processes (DesignWorker.close: pipe closed, process killed)."""
        for name in ("worker", "reporter"):
            if getattr(self, name) is not None:
                getattr(self, name).close()
                setattr(self, name, None)

    def _destroy_interfaces(self) -> None:
        self._stop_lockstep_inputs()
        for s in self.subs:
            self.destroy_subscription(s)
        self.subs = []
        if self.io is not None:
            self.io.destroy_node()
            self.io = None
        self._stop_diagnostics()
        for name in ("pub_force", "pub_design", "pub_diag"):
            pub = getattr(self, name)
            if pub is not None:
                self.destroy_publisher(pub)
                setattr(self, name, None)
        self.core = None

    def stop_and_zero(self) -> None:
        """Stop the loop, then publish zero force once: the last command this node ever publishes.

        The loop thread is joined, never dropped while it runs (after 1 s it is waited for
        longer, with an error); a lockstep answer in progress finishes first (its lock);
        the final zero closes the publishing gate under the publisher's lock, so no thread
        can publish after it, whatever it is doing.
        """
        self.active_flag = False
        if self.loop is not None:
            if not self.loop.stop(1.0):
                self.get_logger().error("control loop thread did not stop within 1 s; waiting for it")
                if not self.loop.stop(5.0):
                    self.get_logger().error("control loop thread still running after 6 s; the publishing "
                                            "gate closes anyway")
            self.get_logger().info("loop summary: " + json.dumps(self._summary()))
            if not self.loop.running:
                self.loop = None
        with self._lockstep_lock:
            if self.pub_force is not None and self.context.ok() and not self._closed:
                # lockstep: stamped in simulated time, just after the last step answered
                stamp = self.last_lockstep_stamp + 1 if self.mode == "lockstep" and self.last_lockstep_stamp >= 0 \
                    else time.time_ns()
                self._publish_force(0.0, stamp, final=True)

    def _summary(self, last: int | None = None) -> dict:
        """Loop statistics (the newest ``last`` ticks) and every counter: loop summary and /diagnostics."""
        out = {}
        if self.loop is not None:
            try:
                out.update({k: round(v, 3) for k, v in {**self.loop.stats.summary(last),
                                                        **self.phases.summary(last)}.items()})
            except RuntimeError:
                pass  # a buffer changed under us; next time
        if self.core is not None:
            c = self.core.counters
            out.update(ok_ticks=c.ok, saturated=c.saturated, stale_input=c.stale, bad_input=c.bad,
                       missing_input=c.missing, stamp_skew=c.skew, future_stamp=c.future_stamp,
                       out_of_order=c.out_of_order, implausible=c.implausible, malformed=c.malformed)
            if c.latency_count:  # DDS receive time - header stamp
                out.update(transport_latency_mean_us=round(c.latency_sum_ns / c.latency_count / 1e3, 1),
                           transport_latency_max_us=round(c.latency_max_ns / 1e3, 1))
        out.update(tuning_accepted=self.tuning["accepted"], tuning_refused=self.tuning["refused"],
                   design_worker_errors=self.tuning["worker_errors"])
        return out

    # --- the loop ----------------------------------------------------------------------------
    def _tick(self, k: int, deadline: float) -> None:
        core = self.core
        if core is None or self._closed:
            return
        clock = time.perf_counter  # the phases of the tick, for the breakdown in /diagnostics
        t0 = clock()
        got_d, got_v = self.poll_disp.drain_with_time(), self.poll_vel.drain_with_time()
        t1 = clock()
        now = time.time_ns()  # after the takes, on the clock the plant stamps with: age = now - stamp
        if got_d is not None:
            core.put_disp(sample_from_cdr(got_d[0], got_d[1], "position", self._read_disp), now)
        if got_v is not None:
            core.put_vel(sample_from_cdr(got_v[0], got_v[1], "velocity", self._read_vel), now)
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

    def _publish_force(self, u: float, stamp: int, final: bool = False) -> None:
        """Publish one force; ``final``: the last one (zero), after which nothing is published."""
        self._send_force(self._encode_force(u, stamp), final)

    @staticmethod
    def _encode_force(u: float, stamp: int) -> bytes:
        if not math.isfinite(u):  # the core never returns one; this is the last guard
            u = 0.0
        return cdr.encode_wrench_stamped(stamp, (float(u), 0.0, 0.0), frame_id="main_mass")

    def _send_force(self, data: bytes, final: bool = False) -> None:
        with self._pub_lock:
            if self.pub_force is not None and not self._closed:
                self.pub_force.publish(data)
                self._closed = final

    def _lockstep_inputs(self) -> None:
        """lockstep: take each sensor message as it arrives (in order) and answer each new pair."""
        try:
            while not self._lockstep_stop.is_set():
                core = self.core
                got = False
                for raw, _ in self.poll_disp.take_all():  # lockstep: simulated time only
                    core.put_disp(sample_from_cdr(raw, 0, "position", self._read_disp))
                    got = True
                for raw, _ in self.poll_vel.take_all():
                    core.put_vel(sample_from_cdr(raw, 0, "velocity", self._read_vel))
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
            if self.mode != "lockstep" or not self.active_flag or core is None or core.disp is None \
                    or core.vel is None:
                return
            s = core.disp.stamp_ns
            if s != core.vel.stamp_ns or s <= self.last_lockstep_stamp:
                return
            self.last_lockstep_stamp = s
            u, _, status = core.tick(None)  # simulated time: never stale by the wall clock
            self._publish_force(u, s)  # under the lock: never after stop_and_zero's final zero
        if status not in ("ok", "saturated"):
            self._warn_zero(status)

    # --- live tuning -------------------------------------------------------------------------
    def _rate_limit(self, params):
        """Every set-parameters request, before rclpy checks it: at most one per tuning.min_interval
        (refused ones too: each costs the executor's Python, which the loop may wait for). Sleeping
        releases the GIL; the loop runs on. The request goes on unchanged."""
        if self.core is not None:  # running: at configure nothing competes
            wait = self._last_change + self.min_interval - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            self._last_change = time.monotonic()
        return params

    def _on_set_parameters(self, params) -> SetParametersResult:
        names = {p.name for p in params}
        tunable = {p.name for p in SCHEMA if p.tunable}
        if not self.allow_runtime and names & tunable:
            return SetParametersResult(successful=False, reason=(
                f"tuning.allow_runtime is false: {sorted(names & tunable)} cannot change at run time"))
        if self.core is None:
            return SetParametersResult(successful=True)  # validated at configure
        if self.worker is None:
            return SetParametersResult(successful=False, reason="live tuning is off")
        values = {**self._values, **{p.name: p.value for p in params if p.name in self._values}}
        # derived and validated in the worker process: this thread waits in recv, without the GIL;
        # answered as soon as it validates (the topic's report comes later, from the report thread)
        try:
            design, policy = self.worker.call(values)
        except ValueError as e:
            self.tuning["refused"] += 1
            self._log_tuning(f"parameter change rejected, old gains kept: {e}", warn=True)
            return SetParametersResult(successful=False, reason=str(e))
        except WorkerError as e:
            self.tuning["worker_errors"] += 1
            self.get_logger().error(f"parameter change rejected: {e}")
            return SetParametersResult(successful=False, reason=str(e))
        try:
            self.core.swap(Active(design, make_law(design.control, design.gains), design.control.force_limit,
                                  policy))  # whole, between two ticks
        except ValueError as e:  # the C tick cannot run this law (tmd_control.ros.ctick)
            self.tuning["refused"] += 1
            return SetParametersResult(successful=False, reason=str(e))
        self._values = values
        self.tuning["accepted"] += 1
        self._log_tuning(f"parameter change accepted: {sorted(names)}")
        with self._report_cond:  # its report follows (the report thread), unless a newer design overtakes it
            self._report_next = design
            self._report_cond.notify()
        return SetParametersResult(successful=True)

    def _log_tuning(self, text: str, warn: bool = False) -> None:
        """Log a tuning outcome, at most about twice a second (a storm of requests must not
        cost the loop's process a log line each: rclpy's logger inspects the caller's frame)."""
        now = time.monotonic()
        if now - self._last_tuning_log < 0.5:
            self._tuning_unlogged += 1
            return
        more = f" ({self._tuning_unlogged} more changes since the last line)" if self._tuning_unlogged else ""
        self._last_tuning_log, self._tuning_unlogged = now, 0
        if warn:  # two call sites: rclpy's logger refuses a severity change at one
            self.get_logger().warning(text + more)
        else:
            self.get_logger().info(text + more)

    def _report_thread(self) -> None:
        """Publish the report of the newest tuned design, computed by the report worker (this
        thread waits in recv, without the GIL); a design overtaken while queued is skipped."""
        while True:
            with self._report_cond:
                while self._report_next is None and not self._report_stop:
                    self._report_cond.wait()
                if self._report_stop:
                    return
                design, self._report_next = self._report_next, None
            try:
                if self.reporter is None:  # started on first use: a node never tuned spawns one process, not two
                    self.reporter = DesignWorker(design_topic_text)
                text = self.reporter.call(design)
            except (ValueError, WorkerError) as e:
                if not self._report_stop:
                    self.get_logger().error(f"design report not published: {e}")
                continue
            with self._report_cond:
                if self._report_next is not None or self._report_stop:
                    continue  # a newer design is waiting: its report replaces this one
            try:
                self.pub_design.publish(String(data=text))
            except Exception as e:  # a publisher destroyed under us at shutdown: end quietly
                if not self._report_stop:
                    self.get_logger().error(f"design report not published: {type(e).__name__}: {e}")
                return

    # --- diagnostics -------------------------------------------------------------------------
    def _diagnostics_thread(self) -> None:
        while not self._diag_stop.wait(1.0):
            try:
                self._publish_diagnostics()
            except Exception as e:  # a publisher destroyed under us at shutdown: end quietly
                if not self._diag_stop.is_set():
                    self.get_logger().error(f"diagnostics stopped: {type(e).__name__}: {e}")
                return

    def _publish_diagnostics(self) -> None:
        if self.pub_diag is None or self.core is None:
            return
        c = self.core.counters
        values = {"state": "active" if self.active_flag else "inactive", "mode": self.mode,
                  **self._summary(last=2000), "last_problem": c.last_problem}
        level, message = controller_health(self.fatal, self.active_flag, c)
        exc = self.core.active.design.control.excitation
        if exc is not None and not self.fatal:  # law 'excitation': say it runs without feedback
            values["open_loop"] = "true"
            message = (f"running OPEN LOOP: excitation {exc.type} {exc.amplitude:g} N peak, "
                       f"{exc.f_min:g}-{exc.f_max:g} Hz, no feedback" + ("" if self.active_flag else " (inactive)"))
        self.pub_diag.publish(diagnostic_array(self, f"{NODE_NAME}: control loop", level, message, values))


class _Controller(ControllerNode):
    """The process's node: autostart through the lifecycle, stop with zero force."""

    _interrupted = False

    def interrupt(self) -> None:
        """SIGINT/SIGTERM (run_node's handler) during start(): do not go on to activation;
        during configure (seconds of derivation and certificates on a loaded machine) stop at once."""
        self._interrupted = True
        if self._interruptible:
            self._interruptible = False
            raise Interrupted()

    def start(self) -> int:
        if not self.get_parameter("autostart").value:
            self.get_logger().info("autostart false: waiting for lifecycle transitions")
            return 0
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS and not self._interrupted:
            self.get_logger().error("configuration failed: the controller will not run an invalid design")
            return 1
        if self._interrupted:  # SIGINT while configuring: stop here, never start the loop
            return 0
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            self.get_logger().error("activation failed")
            return 1
        return 0

    def stop(self) -> None:
        self.stop_and_zero()
        stop_mark("loop stopped, zero published")
        self._stop_lockstep_inputs()  # before rclpy tears the wait set's entities down
        self._stop_diagnostics()
        stop_mark("threads stopped")
        self.close_worker()
        stop_mark("workers stopped")


def main(argv=None) -> None:
    exit_process(run_node(_Controller, argv if argv is not None else sys.argv))


if __name__ == "__main__":
    main()
