"""A storm of live parameter changes against the real tmd-controller: what it costs the loop.

    python test/bench/tuning_storm.py [--seconds S] [--storms N] [--hogs N] [--rate R] [-p name:=value ...]

Starts tmd-controller (config/controller.yaml: realtime, SCHED_FIFO when permitted) and a
stand-in plant (test/fake_sensors.py, constant readings at 1 kHz), then measures, from the
controller's own /diagnostics (its tick count, overruns and zero-force counters):

  - (after one request answered, its design reported and 2 s: the worker processes have started up)
  - an undisturbed window of S s (no requests), then N times (``--storms``):
  - a storm window of S s: SetParameters requests, valid and invalid mixed (the fault test's
    list, test/test_faults_tuning.py), each sent as soon as the previous one is answered
    (``--rate R``: at most R per second),
  - another undisturbed window of S s (the machine's load may drift: each storm is compared
    with the undisturbed windows either side of it),

and prints per window: loop rate [Hz], its ratio to the undisturbed rate, zero-force ticks,
overruns (ticks that started more than one period late: a gap > 2 ms between two ticks at
1 kHz), the largest period error (over the window's diagnostics from t0 + 2 s, each covering
its last 2 s), the requests answered accepted / refused, and the time the machine itself
stopped (ROS-free probes, as in soak.py). ``--hogs N`` runs N busy processes (``while True:
pass``) throughout.
``-p`` passes a parameter to the controller (e.g. ``-p tuning.min_interval:=0.0``).
``--controller-root DIR``: run the controller from another checkout of the project (its
tmd_control package and config/controller.yaml), e.g. ``git archive`` of an older commit,
to compare before and after with the same benchmark.
``--profile FILE``: py-spy (``--py-spy``, default /tmp/tools/bin/py-spy) records the controller's
threads during the storm, GIL holders only (``--gil``), as raw folded stacks; a summary of the
heaviest frames per thread is printed. Set ROS_DOMAIN_ID.
"""
from __future__ import annotations

import argparse
import collections
import json
import os
import subprocess
import sys
import tempfile
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(ROOT, "test"))
sys.path.insert(0, ROOT)

ZERO_KEYS = ("stale_input", "bad_input", "missing_input", "stamp_skew")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="length of each window [s]")
    ap.add_argument("--storms", type=int, default=3, help="storm windows, each between two undisturbed ones")
    ap.add_argument("--hogs", type=int, default=0, help="busy processes running throughout")
    ap.add_argument("--rate", type=float, default=0.0, help="requests per second at most (0: as fast as answered)")
    ap.add_argument("--controller-root", metavar="DIR", help="the controller from this checkout (before/after)")
    ap.add_argument("--profile", metavar="FILE", help="py-spy record --gil of the controller during the storm")
    ap.add_argument("--py-spy", default="/tmp/tools/bin/py-spy", help="the py-spy executable")
    ap.add_argument("-p", action="append", default=[], metavar="NAME:=VALUE", help="a controller parameter")
    a = ap.parse_args()
    if a.seconds <= 0:
        print(f"--seconds {a.seconds}: must be > 0", file=sys.stderr)
        return 2
    if "ROS_DOMAIN_ID" not in os.environ:
        print("set ROS_DOMAIN_ID (a domain of your own) first", file=sys.stderr)
        return 2

    import rclpy  # noqa: F401 (after the argument checks: a bad option answers at once)

    from soak import start_probes, stop_probes

    tmp = tempfile.mkdtemp(prefix="tuning_storm_")
    probes = start_probes(tmp)  # the machine's own stalls, ROS-free (soak.py): per window below
    try:
        return _run(a, tmp, probes)
    finally:
        stop_probes(probes)


def _run(a, tmp: str, probes) -> int:
    """The controller, the stand-in plant and the windows (``main``'s probes measure beside them)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.srv import SetParameters
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from std_msgs.msg import String

    from ros_helpers import CpuHogs, Proc, Ros, executable, wait_for
    from soak import machine_lost, probe_gaps, probe_report
    from test_faults_tuning import X, V, requests

    extra = [arg for p in a.p for arg in ("-p", p)]
    rows = []  # (stamp [s], values) of the controller's /diagnostics
    with CpuHogs(a.hogs):
        sensors = Proc([sys.executable, f"{ROOT}/test/fake_sensors.py", *map(str, X + V), "--fifo", "70"],
                       f"{tmp}/sensors.log")  # SCHED_FIFO where permitted, as the real plant
        croot = os.path.abspath(a.controller_root or ROOT)
        env = {**os.environ, "PYTHONPATH": croot} if a.controller_root else None
        ctrl = Proc([executable("tmd-controller"), "--ros-args", "--params-file", f"{croot}/config/controller.yaml",
                     *extra], f"{tmp}/controller.log", env=env)
        ros = Ros()
        try:
            node = ros.add(Node("tuning_storm_bench", context=ros.context))

            def on_diag(m):
                for st in m.status:
                    if st.name.lstrip("/").startswith("tmd_controller"):
                        rows.append((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
                                     {kv.key: kv.value for kv in st.values}))
            node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
            designs = []  # the latched design topic: its report worker starts with the first accepted change
            node.create_subscription(String, "design", lambda m: designs.append(m.data),
                                     QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
            cli = node.create_client(SetParameters, "/tmd_controller/set_parameters")
            if not cli.wait_for_service(30):
                print(f"no parameter service; controller log: {tmp}/controller.log", file=sys.stderr)
                return 1
            if not wait_for(lambda: rows and float(rows[-1][1].get("ok_ticks", 0)) > 1000, 30):
                print(f"the controller does not run; its log: {tmp}/controller.log", file=sys.stderr)
                return 1
            warm = []
            _storm(cli, threading.Event(), warm, requests()[:1], 0.0, SetParameters, Parameter, once=True)
            wait_for(lambda: designs and json.loads(designs[-1])["design"]["c1a"] == warm[0][1], 30)
            n = len(rows)
            wait_for(lambda: len(rows) >= n + 2, 10)
            print(f"load {' '.join(f'{v:.2f}' for v in os.getloadavg())}, {a.hogs} hogs, "
                  f"windows of {a.seconds:g} s, extra parameters {a.p or 'none'}", flush=True)

            def window(storm: bool) -> dict:
                n = len(rows)
                wait_for(lambda: len(rows) > n, 5)
                i0 = len(rows) - 1
                t0, v0 = rows[i0]
                cpu0 = _cpu_s(ctrl.p.pid)
                spy = subprocess.Popen([a.py_spy, "record", "--gil", "--nonblocking", "--threads", "-r", "1000",
                                        "-f", "raw", "-o", a.profile, "-d", str(int(a.seconds)), "-p", str(ctrl.p.pid)],
                                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) \
                    if storm and a.profile else None
                stop, answers = threading.Event(), []
                th = threading.Thread(target=_storm, args=(cli, stop, answers, requests(), a.rate,
                                                           SetParameters, Parameter)) if storm else None
                if th:
                    th.start()
                wait_for(lambda: rows[-1][0] >= t0 + a.seconds, a.seconds + 30, step=0.05)
                i1 = len(rows) - 1
                t1, v1 = rows[i1]
                # each row covers its last 2 s (summary(last=2000) at 1 Hz): from the second after t0 on
                err_max = max((float(v.get("period_err_max_us", 0)) for _, v in rows[i0 + 2:i1 + 1]), default=0.0)
                cpu1 = _cpu_s(ctrl.p.pid)
                stop.set()
                if th:
                    th.join(15)
                if spy:
                    spy.wait(30)

                def delta(key):
                    return float(v1.get(key, 0)) - float(v0.get(key, 0))
                return dict(rate=delta("ticks") / (t1 - t0), zero=int(sum(delta(k) for k in ZERO_KEYS)),
                            overruns=int(delta("overruns")), err_max=err_max,
                            accepted=sum(1 for *_, got in answers if got),
                            refused=sum(1 for *_, got in answers if not got),
                            wrong=sum(1 for _, _, ok, got in answers if ok != got), seconds=t1 - t0, t0=t0,
                            cpu=(cpu1 - cpu0) / (t1 - t0))

            ws = [("undisturbed", window(False))]
            for _ in range(a.storms):  # storms between undisturbed windows: load that drifts shows
                ws += [("storm", window(True)), ("undisturbed", window(False))]
            quiet = [w for name, w in ws if name == "undisturbed"]
            base = sum(w["rate"] for w in quiet) / len(quiet)
            report = probe_report(probes)  # stops them: every window is over
            stalls = probe_gaps([path for _, path in probes])
            print(f"{'window':<12}{'rate Hz':>9}{'ratio':>8}{'zero':>6}{'gaps>2ms':>9}"
                  f"{'err max us':>11}{'accepted':>9}{'refused':>8}{'wrong':>6}{'ctrl CPU %':>11}{'machine ms':>11}")
            for i, (name, w) in enumerate(ws):
                # a storm's ratio is to the mean of the undisturbed windows either side of it
                ref = (ws[i - 1][1]["rate"] + ws[i + 1][1]["rate"]) / 2 if name == "storm" else base
                w["ratio"] = w["rate"] / ref
                lost = machine_lost(stalls, w["t0"], w["t0"] + w["seconds"])[0]
                print(f"{name:<12}{w['rate']:9.1f}{w['ratio']:8.4f}{w['zero']:6d}{w['overruns']:9d}{w['err_max']:11.0f}{w['accepted']:9d}{w['refused']:8d}{w['wrong']:6d}"
                      f"{100 * w['cpu']:11.1f}{lost * 1e3:11.0f}")
            print("machine ms: the time the busiest CPU's ROS-free probe (SCHED_FIFO 90, soak.py) lost in the window "
                  "(gaps over 8 ms): the machine's own stalls, which no storm causes\n" + report)
            storms = [w for name, w in ws if name == "storm"]
            tot = {k: sum(w[k] for w in storms) for k in ("accepted", "refused", "zero", "overruns", "seconds")}
            qz = {k: sum(w[k] for w in quiet) for k in ("zero", "overruns", "seconds")}
            ratios = sorted(w["ratio"] for w in storms)
            answered = tot["accepted"] + tot["refused"]
            print(f"storm: {answered} requests answered in {tot['seconds']:.1f} s ({answered / tot['seconds']:.1f}/s, "
                  f"{tot['accepted']} accepted, {tot['refused']} refused); loop rate during the storms / "
                  f"undisturbed: median {ratios[len(ratios) // 2]:.4f}, worst {ratios[0]:.4f}")
            print(f"zero-force ticks per 10 s: storm {10 * tot['zero'] / tot['seconds']:.1f}, undisturbed "
                  f"{10 * qz['zero'] / qz['seconds']:.1f}; gaps > 2 ms "
                  f"per 10 s: storm {10 * tot['overruns'] / tot['seconds']:.1f}, undisturbed "
                  f"{10 * qz['overruns'] / qz['seconds']:.1f}")
            if a.profile and os.path.exists(a.profile):
                _print_profile(a.profile)
            ctrl.interrupt()
            ctrl.wait(10)
            text = ctrl.text()
            summary = [line for line in text.splitlines() if "loop summary" in line]
            if summary:
                print(summary[-1][-600:])
            if "Traceback" in text:
                print(f"controller traceback: see {tmp}/controller.log", file=sys.stderr)
                return 1
        finally:
            ros.close()
            ctrl.close()
            sensors.close()
    return 0


def _cpu_s(pid: int) -> float:
    """User + system CPU of a process so far [s] (/proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _print_profile(path: str, top: int = 12) -> None:
    """GIL samples per thread and the frames (inclusive) that hold it most, from py-spy's raw output."""
    threads, frames, total = collections.Counter(), collections.Counter(), 0
    with open(path) as f:
        for line in f:
            stack, _, count = line.rstrip().rpartition(" ")
            parts = stack.split(";")
            threads[parts[0]] += int(count)
            for fr in set(parts[1:]):
                frames[fr] += int(count)
            total += int(count)
    print(f"GIL held in {total} samples; per thread: " + ", ".join(f"{t} {c}" for t, c in threads.most_common()))
    for fr, c in frames.most_common(top):
        print(f"  {c:6d}  {fr}")


def _storm(cli, stop, answers, reqs, rate, SetParameters, Parameter, once=False):
    """Send ``reqs`` cyclically, each when the previous one was answered (at most ``rate``/s);
    ``once``: each of them once."""
    i = 0
    t_next = time.monotonic()
    while not stop.is_set() and not (once and i >= len(reqs)):
        if rate > 0:
            time.sleep(max(0.0, t_next - time.monotonic()))
            t_next += 1.0 / rate
        name, value, ok = reqs[i % len(reqs)]
        i += 1
        done = threading.Event()
        fut = cli.call_async(SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()]))
        fut.add_done_callback(lambda _: done.set())
        if not done.wait(10):
            print(f"no answer to {name} = {value!r} within 10 s", file=sys.stderr)
            return
        answers.append((name, value, ok, fut.result().results[0].successful))


if __name__ == "__main__":
    sys.exit(main())
