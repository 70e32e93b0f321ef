"""A stand-in plant for tests: constant sensor readings at 1 kHz, stamped with the wall clock.

    python test/fake_sensors.py X1 X2 V1 V2 [--fifo PRIORITY] --ros-args ...
    python test/fake_sensors.py --force U [--fifo PRIORITY] --ros-args ...

``--force U``: a stand-in controller instead, actuator_force = U at 1 kHz.

Its own process, so the readings keep coming at rate whatever the test process does.
``--fifo``: its publishing thread runs SCHED_FIFO at that priority on CPU 0 (as the real
plant's loop does, config/plant.yaml), where permitted: a test that measures the controller
on a loaded machine then does not measure a starved stand-in plant. Exits quietly on
SIGINT/SIGTERM.
"""
import signal
import sys
import time


def main():
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState

    from tmd_control.recording import cdr
    from tmd_control.ros.polling import SENSOR_QOS

    force = float(sys.argv[sys.argv.index("--force") + 1]) if "--force" in sys.argv else None
    x1, x2, v1, v2 = (0.0,) * 4 if force is not None else (float(a) for a in sys.argv[1:5])
    if "--fifo" in sys.argv[:sys.argv.index("--ros-args") if "--ros-args" in sys.argv else None]:
        from tmd_control.runtime.rate_loop import apply_realtime

        for w in apply_realtime(int(sys.argv[sys.argv.index("--fifo") + 1]), cpu=0):
            print(f"fake_sensors: {w}", file=sys.stderr)
    rclpy.init(args=sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    node = Node("fake_sensors" if force is None else "fake_controller")
    if force is not None:
        pf = node.create_publisher(WrenchStamped, "actuator_force", SENSOR_QOS)
    else:
        pd = node.create_publisher(JointState, "relative_displacement", SENSOR_QOS)
        pv = node.create_publisher(JointState, "relative_velocity", SENSOR_QOS)
    names = ("main_mass", "tmd")
    t0, k = time.perf_counter(), 0
    worst = (0.0, 0.0)  # the longest publish [s] and when (for a test that sees stale input)
    while not stop:
        k += 1
        s = time.time_ns()
        c = time.perf_counter()
        if force is not None:
            pf.publish(cdr.encode_wrench_stamped(s, (force, 0.0, 0.0), frame_id="main_mass"))
        else:
            pd.publish(cdr.encode_joint_state(s, names, (x1, x2)))
            pv.publish(cdr.encode_joint_state(s, names, (), (v1, v2)))
        took = time.perf_counter() - c
        if took > worst[0]:
            worst = (took, s * 1e-9)
        wait = t0 + k * 1e-3 - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        elif wait < -0.1:  # far behind: start the schedule again rather than burst
            t0, k = time.perf_counter(), 0
    print(f"fake_sensors: longest publish {worst[0] * 1e3:.1f} ms at {worst[1]:.3f}", file=sys.stderr)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
