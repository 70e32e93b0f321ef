"""Benchmark: the controller's input part of a tick with one JointState (input.form joint_states)
against two (two_topics, the default), same process, same run.

Run: python test/bench/input_forms.py [--ticks N]. A publisher node sends the plant's messages
(pre-encoded CDR, as tmd_plant_sim does) every millisecond; for each form the tick's input
path as the node runs it (SensorInput.take_newest, then put_newest into a ControllerCore, then
the core's tick) is timed over N ticks. Prints p50/p99 [µs] of take, decode+check, law and
their sum for both forms, and the ratio of the sums.
"""
import argparse
import json
import os
import threading
import time

import numpy as np

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=3000)
    args = ap.parse_args()

    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from tmd_control.core.controller import ControllerCore, active_from_params
    from tmd_control.core.schema import CONTROLLER, defaults
    from tmd_control.recording import cdr
    from tmd_control.ros.polling import SENSOR_QOS, io_node
    from tmd_control.ros.sensor_input import subscribe

    ctx = Context()
    rclpy.init(context=ctx)
    pub_node = Node("bench_plant", context=ctx)
    pubs = {t: pub_node.create_publisher(JointState, t, SENSOR_QOS)
            for t in ("relative_displacement", "relative_velocity", "joint_states")}
    names = ("main_mass", "tmd")
    stop = threading.Event()

    def plant():
        k = 0
        while not stop.is_set():
            s = time.time_ns()
            x, v = (0.001 * np.sin(k * 1e-3), 0.0), (0.0, 0.001)
            pubs["relative_displacement"].publish(cdr.encode_joint_state(s, names, x))
            pubs["relative_velocity"].publish(cdr.encode_joint_state(s, names, (), v))
            pubs["joint_states"].publish(cdr.encode_joint_state(s, names, x, v))
            k += 1
            time.sleep(0.001)

    threading.Thread(target=plant, daemon=True).start()
    owner = Node("bench_controller", context=ctx)
    io = io_node(owner)
    active = active_from_params(defaults(CONTROLLER))
    out = {}
    try:
        for form in ("two_topics", "joint_states"):
            inputs = subscribe(io, "realtime", form, names)
            time.sleep(1.0)  # matched
            core = ControllerCore(active)
            take, decode, law = [], [], []
            clock = time.perf_counter
            for _ in range(args.ticks):
                t0 = clock()
                got = inputs.take_newest()
                t1 = clock()
                now = time.time_ns()
                inputs.put_newest(got, core, now)
                t2 = clock()
                core.tick(now)
                t3 = clock()
                take.append(t1 - t0)
                decode.append(t2 - t1)
                law.append(t3 - t2)
                time.sleep(max(0.0, 0.001 - (clock() - t0)))
            total = np.add(np.add(take, decode), law)
            out[form] = {f"{name}_{q}_us": round(float(np.percentile(np.array(v) * 1e6, p)), 1)
                         for name, v in (("take", take), ("decode", decode), ("law", law), ("sum", total))
                         for q, p in (("p50", 50), ("p99", 99))}
            out[form]["ok_ticks"] = core.counters.ok
        out["sum_p50_one_over_two"] = round(out["joint_states"]["sum_p50_us"] / out["two_topics"]["sum_p50_us"], 2)
        print(json.dumps(out, indent=1))
    finally:
        stop.set()
        io.destroy_node()
        owner.destroy_node()
        pub_node.destroy_node()
        rclpy.try_shutdown(context=ctx)


if __name__ == "__main__":
    main()
