"""Process life of a node: rclpy without its signal handlers, spin thread, ordered stop."""
from __future__ import annotations

import os
import signal
import sys
import threading

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions


def run_node(node_factory, argv=None) -> int:
    """Init rclpy without its signal handlers, spin in a thread, stop in order on SIGINT/SIGTERM.

    Order (docs/architecture.md, "Process life"): stop our threads, executor.shutdown(timeout), join the spin
    thread, destroy_node(), rclpy.try_shutdown(). Returns the process exit status.
    """
    # the fixed-rate loop thread shares the GIL with the executor thread: with Python's default
    # 5 ms switch interval a tick can wait milliseconds for it; 100 µs keeps waits short
    sys.setswitchinterval(float(os.environ.get('TMD_SWITCH_INTERVAL', '1e-4')))
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as e:  # rcl's argument parser: a malformed --ros-args / -p value
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"error: cannot parse the command-line ROS arguments: {first}\n"
              f"  a -p value is read as YAML: quote strings holding braces, e.g. "
              f"-p 'disturbance.floor:=\"{{type: sine, amplitude: 0.01, frequency: 1.0}}\"'",
              file=sys.stderr)
        return 1
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        node = node_factory()
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        rclpy.try_shutdown()
        return 1
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spin = threading.Thread(target=_spin, args=(executor,), name="ros_spin", daemon=True)
    spin.start()
    code = node.start() if hasattr(node, "start") else 0
    while code == 0 and not stop.wait(0.05):
        if getattr(node, "fatal", None) or getattr(node, "finished", False):
            code = 1 if node.fatal else 0
            break
    node.stop()  # our threads stopped, zero force published: the safe state is reached
    _exit_watchdog(code, 1.5)
    executor.shutdown(timeout_sec=1.0)
    spin.join(1.0)
    node.destroy_node()
    rclpy.try_shutdown()
    return code


def _exit_watchdog(code: int, seconds: float) -> None:
    """End the process if rclpy's own teardown hangs (seen rarely here): the node already stopped."""
    def fire():
        print(f"shutdown watchdog: rclpy teardown took more than {seconds:g} s; exiting", file=sys.stderr,
              flush=True)
        os._exit(code)
    t = threading.Timer(seconds, fire)
    t.daemon = True
    t.start()


def _spin(executor) -> None:
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
