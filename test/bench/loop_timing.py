"""Benchmark: controller and plant in realtime mode, with and without SCHED_FIFO.

Run (about 70 s): python test/bench/loop_timing.py [--seconds 30]
Prints one JSON object and a table: the controller's achieved rate, period error
p50/p99/max, overruns, compute per tick p99, and the sensor-to-command latency p50/p99
measured by the plant (command receipt time - sensor stamp), per scheduling mode.
Not collected by pytest (test/bench is excluded).
"""
import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.path.dirname(sys.executable)


def summary(log: str) -> dict:
    found = re.findall(r"loop summary: (\{.*\})", log)
    return json.loads(found[-1]) if found else {}


def run(seconds: float, priority: int) -> dict:
    env = dict(os.environ)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["ROS_DOMAIN_ID"] = str(150 + priority % 50)
    rt = ["-p", f"realtime.priority:={priority}"] if priority else []
    with tempfile.TemporaryDirectory() as d:
        clog, plog = open(f"{d}/c.log", "w+"), open(f"{d}/p.log", "w+")
        ctrl = subprocess.Popen([f"{BIN}/tmd-controller", "--ros-args", "--params-file",
                                 f"{ROOT}/config/controller.yaml", *rt, "-p", "realtime.cpu:=1"],
                                stdout=clog, stderr=subprocess.STDOUT, env=env)
        time.sleep(1.0)
        plant = subprocess.Popen([f"{BIN}/tmd-plant-sim", "--ros-args", "--params-file",
                                  f"{ROOT}/config/plant.yaml", "-p", f"sim.duration:={seconds}", *rt,
                                  "-p", "realtime.cpu:=0"],
                                 stdout=plog, stderr=subprocess.STDOUT, env=env)
        plant.wait(seconds + 60)
        ctrl.send_signal(2)
        ctrl.wait(10)
        clog.seek(0)
        plog.seek(0)
        c, p = summary(clog.read()), summary(plog.read())
    return {"controller": c, "plant": p}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=30.0)
    args = ap.parse_args()
    results = {"normal": run(args.seconds, 0)}
    if os.geteuid() == 0:
        results["sched_fifo"] = run(args.seconds, 80)
    print(json.dumps(results, indent=1))
    keys = [("rate_hz", "controller rate [Hz]"), ("period_err_p50_us", "period error p50 [µs]"),
            ("period_err_p99_us", "period error p99 [µs]"), ("period_err_max_us", "period error max [µs]"),
            ("overruns", "overruns"), ("compute_p99_us", "compute per tick p99 [µs]")]
    print(f"{'':32s}" + "".join(f"{m:>14s}" for m in results))
    for k, label in keys:
        print(f"{label:32s}" + "".join(f"{results[m]['controller'].get(k, float('nan')):14.1f}" for m in results))
    for k, label in (("command_latency_p50_us", "sensor→command p50 [µs]"),
                     ("command_latency_p99_us", "sensor→command p99 [µs]")):
        print(f"{label:32s}" + "".join(f"{results[m]['plant'].get(k, float('nan')):14.1f}" for m in results))


if __name__ == "__main__":
    main()
