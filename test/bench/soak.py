"""Soak benchmark: the full rig (plant, controller, recorder) for N minutes, realtime.

    python test/bench/soak.py --minutes 10 [--out DIR]

Started as tmd-run starts it (config/controller.yaml, config/plant.yaml: floor noise and
a 20 N pulse every 5 s, recorder in wall time). Prints, per minute, what each node did
(from its /diagnostics: plant steps and commands, controller ticks and law ticks, bag
bytes written), the resident memory of each process (and of its children, e.g. the
design worker) at start and end, the nodes' final loop summaries, and every fault
counter that moved. On an idle machine it must show no growth and no fault.
Beside the rig, one ROS-free probe per CPU (SCHED_FIFO 90, pinned, 1 ms sleeps) reports
how long the machine itself stopped running it: stalls the rig cannot cause or avoid. Each
warning or error the nodes logged during the run is listed beside the time the probes lost
in the 250 ms before it: those with none are the rig's own faults.
Not a test: a benchmark to read (exit status 1 only when a node failed).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
FAULT_KEYS = ("stale_input", "bad_input", "missing_input", "stamp_skew", "future_stamp", "out_of_order",
              "implausible", "malformed", "overruns", "missed_commands", "watchdog_faults", "catch_up_steps",
              "design_worker_errors")


#: one CPU's stall probe (argv: CPU, SCHED_FIFO priority): prints every gap between 1 ms sleeps longer than
#: 2 ms (a wake-up over 1 ms late: what an overrun is to a 1 kHz loop) [ms] and when it ended (no ROS, no GIL)
MACHINE_PROBE = """
import os, sys, time
os.sched_setaffinity(0, {int(sys.argv[1])})
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(sys.argv[2])))
except OSError:
    print("normal-scheduler", flush=True)
prev = time.perf_counter()
while True:
    time.sleep(0.001)
    now = time.perf_counter()
    if now - prev > 0.002:
        print(f"{(now - prev) * 1e3:.1f} {time.time():.3f}", flush=True)  # the gap [ms], when it ended [s]
    prev = now
"""


def start_probes(out: str, at: list[tuple[int, int]] | None = None) -> list[tuple[subprocess.Popen, str]]:
    """The machine-stall probes, each writing its gaps to a file in ``out``: one per (CPU, SCHED_FIFO
    priority) of ``at``, by default one per CPU at priority 90 (above every node's loop)."""
    probes = []
    for cpu, prio in at or [(c, 90) for c in sorted(os.sched_getaffinity(0))]:
        path = os.path.join(out, f"machine_probe_cpu{cpu}{'' if prio == 90 else f'_fifo{prio}'}.txt")
        probes.append((subprocess.Popen([sys.executable, "-c", MACHINE_PROBE, str(cpu), str(prio)],
                                        stdout=open(path, "w"),
                                        start_new_session=True), path))
    return probes


def stop_probes(probes: list[tuple[subprocess.Popen, str]]) -> None:
    """Stop the probes (again is harmless): also when the run failed, so none is left running."""
    for p, _ in probes:
        p.kill()
        p.wait(5)


def probe_report(probes: list[tuple[subprocess.Popen, str]]) -> str:
    """Stop the probes; one line per CPU: stalls over 2 (a 1 kHz overrun) / 8 / 20 (sensor timeout) / 50 ms
    (watchdog), worst."""
    stop_probes(probes)
    lines = []
    for (_, path), stalls in zip(probes, probe_gaps([path for _, path in probes])):
        gaps = [(end - start) * 1e3 for start, end in stalls]
        how = " (normal scheduler: not permitted)" if "normal-scheduler" in open(path).read().split() else ""
        lines.append(f"  {os.path.basename(path)[14:-4]}: {len(gaps)} over 2 ms, {sum(g > 8 for g in gaps)} over 8, "
                     f"{sum(g > 20 for g in gaps)} over 20, "
                     f"{sum(g > 50 for g in gaps)} over 50, worst {max(gaps, default=0.0):.1f} ms{how}")
    return "\n".join(lines)


LOG_LINE = re.compile(r"^\[(WARN|ERROR)\] \[(\d+\.\d+)\] \[([^\]]+)\]: (.*)$")


def probe_gaps(probe_paths: list[str]) -> list[list[tuple[float, float]]]:
    """Per CPU, each gap the probe saw as (start, end) wall time [s] (a line cut when the probe was
    killed, or "normal-scheduler", skipped)."""
    out = []
    for path in probe_paths:
        fields = (line.split() for line in open(path).read().splitlines())
        out.append([(float(end) - float(gap) / 1e3, float(end)) for gap, end in (f for f in fields if len(f) == 2)])
    return out


def machine_lost(stalls: list[list[tuple[float, float]]], a: float, b: float) -> tuple[float, float]:
    """What the probes lost in [a, b] [s]: the busiest CPU's gaps summed, and the longest gap (clipped)."""
    lost, longest = 0.0, 0.0
    for gaps in stalls:
        near = [min(e, b) - max(s, a) for s, e in gaps if e > a and s < b]
        lost, longest = max(lost, sum(near)), max([longest, *near])
    return lost, longest


#: how far before a log line its cause can lie [s]: the controller's zero-force warning comes from a
#: 1 Hz summary (the C tick's warning thread), up to a second after the ticks it counts; others at once
ZERO_FORCE_LOOKBACK_S, LOOKBACK_S = 1.05, 0.25


def lookback(text: str) -> float:
    return ZERO_FORCE_LOOKBACK_S if text.startswith("zero force") else LOOKBACK_S


#: the timeout a fault's log line stands for [s], by its text: the machine explains the fault only when
#: the probes saw it stop for longer than that at that moment (the shipped config's values)
TIMEOUTS = (("stale input", 0.02, "control.sensor_timeout"), ("watchdog", 0.05, "actuator.command_timeout"))


def fault_episodes(logs: list[str], stalls: list[list[tuple[float, float]]], t_from: float, t_to: float) -> str:
    """Each warning or error the nodes logged in [t_from, t_to] (wall time [s]), beside what the
    machine-stall probes lost before it (:func:`lookback`: a second for a zero-force warning, 250 ms
    for others) to 5 ms after: the time the busiest CPU's probe did not run (its gaps over 2 ms,
    summed) and the longest gap on any CPU.

    The controller logs a zero-force cause at most once a second, so an episode may stand for
    several; the plant logs each watchdog trip.
    ``stalls``: the probes' gaps (``probe_gaps``). A fault with a timeout (:data:`TIMEOUTS`) is the
    machine's when a probe gap in its window was longer than the timeout, else the rig's own; the
    last line counts both.
    """
    rows, machine, own = [], 0, 0
    for log in logs:
        for line in open(log, errors="replace").read().splitlines():
            m = LOG_LINE.match(line)
            if not m or not t_from <= float(m[2]) <= t_to:
                continue
            t = float(m[2])
            lost, longest = machine_lost(stalls, t - lookback(m[4]), t + 0.005)
            timeout = next((tmo for key, tmo, _ in TIMEOUTS if key in m[4]), None)
            verdict = ""
            if timeout is not None:
                is_machine = longest > timeout
                machine, own = machine + is_machine, own + (not is_machine)
                verdict = (f"machine's: stopped > {timeout * 1e3:.0f} ms  " if is_machine else
                           f"rig's own: machine < {timeout * 1e3:.0f} ms  ")
            stall = f"machine lost {lost * 1e3:5.1f} ms, longest {longest * 1e3:5.1f}" if longest else \
                "no machine stall                       "
            rows.append((t, f"  {t - t_from:8.3f} s  {stall}  {verdict}{m[3]}: {m[4][:100]}"))
    rows.sort()
    rule = "; ".join(f"{key}: {name} {tmo * 1e3:.0f} ms" for key, tmo, name in TIMEOUTS)
    total = (f"  {len(rows)} episodes; of the {machine + own} with a timeout ({rule}), {machine} while the probes "
             f"saw the machine stop longer than it, {own} the rig's own")
    return "\n".join([r for _, r in rows] + [total])


def rss_kb(pid: int) -> int:
    """Resident memory [kB] of a process and all its descendants."""
    total = 0
    try:
        with open(f"/proc/{pid}/status") as f:
            total += next(int(line.split()[1]) for line in f if line.startswith("VmRSS"))
    except (OSError, StopIteration):
        return 0
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            for child in f.read().split():
                total += rss_kb(int(child))
    except OSError:
        pass
    return total


def major_faults(pid: int) -> int | None:
    """The process's major page faults so far (pages read back from disk: a code or data page the
    kernel had reclaimed, which stalls the thread that touches it)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[9])
    except (OSError, IndexError, ValueError):
        return None


class Diagnostics:
    """The newest /diagnostics values per status name, read in a thread of this process."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor

        rclpy.init()
        self.node = rclpy.create_node("soak_diagnostics")
        self.latest: dict[str, dict[str, str]] = {}
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on, 50)
        self.ex = SingleThreadedExecutor()
        self.ex.add_node(self.node)
        self.th = threading.Thread(target=self._spin, daemon=True)
        self.th.start()

    def _spin(self):
        try:
            self.ex.spin()
        except Exception:
            pass

    def _on(self, m):
        for st in m.status:
            self.latest[st.name.split(":")[0].rpartition("/")[2]] = {kv.key: kv.value for kv in st.values}

    def value(self, node: str, key: str) -> float:
        try:
            return float(self.latest.get(node, {}).get(key, "nan"))
        except ValueError:
            return float("nan")

    def close(self):
        import rclpy

        self.ex.shutdown(1.0)
        self.node.destroy_node()
        rclpy.try_shutdown()


def start(name: str, module: str, args: list[str], logdir: str) -> tuple[subprocess.Popen, str]:
    log = os.path.join(logdir, f"{name}.log")
    p = subprocess.Popen([sys.executable, "-u", "-m", module, "--ros-args", *args], stdout=open(log, "w"),
                         stderr=subprocess.STDOUT, start_new_session=True, cwd=ROOT)
    return p, log


def wait_text(log: str, text: str, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if text in open(log, errors="replace").read():
            return True
        time.sleep(0.1)
    return False


def chunk_index_line(bag: str, growth_mb: float) -> str:
    """How much of the recorder's growth is the MCAP summary's chunk index of its last file, which the
    mcap Writer must keep until the file closes (test/bench/recorder_memory.py: about 1 kB a chunk)."""
    from mcap.reader import make_reader

    from recorder_memory import kept_bytes

    from tmd_control.recording.bag import bag_files

    try:
        with open(bag_files(bag)[-1], "rb") as f:
            stats = make_reader(f).get_summary().statistics
        chunks = stats.chunk_count
    except Exception as e:  # a cut or missing file: say so, the rest of the report stands
        return f"  (recorder's chunk index not counted: {type(e).__name__}: {e})"
    per_chunk = kept_bytes(200, max(1, round(stats.message_count / max(chunks, 1))), 5000.0)["all"] / 199  # as recorded
    index = chunks * per_chunk / 1e6
    return (f"  of the recorder's {growth_mb:+.1f} MB: its last file's MCAP chunk index, "
            f"{chunks} chunks x {per_chunk:.0f} B = {index:.1f} MB, which the mcap Writer keeps until the file closes "
            f"(a split resets it: "
            f"max_bag_duration); the rest {growth_mb - index:+.1f} MB")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--out", help="folder for the bag and logs (default: a temporary one, deleted)")
    a = ap.parse_args(argv)
    out = a.out or tempfile.mkdtemp(prefix="tmd_soak_")
    os.makedirs(out, exist_ok=True)
    bag = os.path.join(out, "soak")
    seconds = a.minutes * 60.0
    diag = Diagnostics()
    procs: dict[str, tuple[subprocess.Popen, str]] = {}
    status = 0
    probes = start_probes(out)
    try:
        procs["recorder"] = start("recorder", "tmd_control.ros.recorder_node",
                                  ["-p", f"out:={bag}", "-p", "time:=wall"], out)
        assert wait_text(procs["recorder"][1], "ready", 30), "recorder did not start"
        procs["controller"] = start("controller", "tmd_control.ros.controller_node",
                                    ["--params-file", f"{ROOT}/config/controller.yaml"], out)
        wait_text(procs["recorder"][1], "matched publisher of /actuator_force", 30)
        procs["plant"] = start("plant", "tmd_plant_sim.node",
                               ["--params-file", f"{ROOT}/config/plant.yaml", "-p", f"sim.duration:={seconds}",
                                "-p", "sim.wait_for_recorder:=true"], out)
        assert wait_text(procs["plant"][1], "plant sim", 30), "plant did not start"
        while diag.value("tmd_plant_sim", "steps") != diag.value("tmd_plant_sim", "steps") or \
                diag.value("tmd_plant_sim", "steps") < 1:
            time.sleep(0.2)
        time.sleep(2.0)  # warmed up: memory and counters measured from here
        wall0 = time.time()
        rss0 = {n: rss_kb(p.pid) for n, (p, _) in procs.items()}
        majflt0 = {n: major_faults(p.pid) for n, (p, _) in procs.items()}
        faults0 = {(n, k): diag.value(n, k) for n in ("tmd_plant_sim", "tmd_controller") for k in FAULT_KEYS}
        print(f"soak: {a.minutes:g} min, full rig realtime, logs in {out}")
        print(f"{'min':>4} {'plant steps':>12} {'commands':>9} {'ctrl ticks':>11} {'law ticks':>10} "
              f"{'bag MB':>7} {'RSS plant/ctrl/rec [MB]':>24}")
        t0 = time.monotonic()
        last = {"steps": diag.value("tmd_plant_sim", "steps"), "cmd": diag.value("tmd_plant_sim", "commands"),
                "ticks": diag.value("tmd_controller", "ticks"),
                "law": diag.value("tmd_controller", "ok_ticks") + diag.value("tmd_controller", "saturated"),
                "bag": 0}
        minute = 0
        rss1 = dict(rss0)
        majflt1 = dict(majflt0)
        faults1 = dict(faults0)
        while procs["plant"][0].poll() is None:
            time.sleep(0.5)
            # while the plant runs (newest /diagnostics: up to ~1.5 s before its end): the
            # controller's ticks after the plant stopped are stale by design and do not count
            faults1 = {(n, k): diag.value(n, k) for n in ("tmd_plant_sim", "tmd_controller") for k in FAULT_KEYS}
            rss1.update({n: r for n, (p, _) in procs.items() if (r := rss_kb(p.pid))})  # newest while alive
            majflt1.update({n: f for n, (p, _) in procs.items() if (f := major_faults(p.pid)) is not None})
            if any(p.poll() is not None for n, (p, _) in procs.items() if n != "plant"):
                status = 1
                print("a node stopped during the soak", file=sys.stderr)
                break
            if time.monotonic() - t0 >= 60.0 * (minute + 1):
                minute += 1
                now = {"steps": diag.value("tmd_plant_sim", "steps"),
                       "cmd": diag.value("tmd_plant_sim", "commands"),
                       "ticks": diag.value("tmd_controller", "ticks"),
                       "law": diag.value("tmd_controller", "ok_ticks") + diag.value("tmd_controller", "saturated"),
                       "bag": sum(os.path.getsize(os.path.join(bag, f)) for f in os.listdir(bag))
                       if os.path.isdir(bag) else 0}
                rss = "/".join(f"{rss_kb(procs[n][0].pid) / 1024:.0f}" for n in ("plant", "controller", "recorder"))
                print(f"{minute:4d} {now['steps'] - last['steps']:12.0f} {now['cmd'] - last['cmd']:9.0f} "
                      f"{now['ticks'] - last['ticks']:11.0f} {now['law'] - last['law']:10.0f} "
                      f"{(now['bag'] - last['bag']) / 1e6:7.1f} {rss:>24}", flush=True)
                last = now
        time.sleep(1.5)  # the last diagnostics
        faults1.update({("tmd_plant_sim", k): diag.value("tmd_plant_sim", k) for k in FAULT_KEYS})  # its final ones
    finally:
        for name in ("plant", "controller", "recorder"):
            if name in procs and procs[name][0].poll() is None:
                p = procs[name][0]
                os.killpg(p.pid, signal.SIGINT)
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait(5)
        diag.close()
        stop_probes(probes)
    print("the machine itself, ROS-free SCHED_FIFO probes (1 ms sleeps), gaps:\n" + probe_report(probes))
    stepping = re.findall(r"\[(\d+\.\d+)\] \[tmd_plant_sim\]: stepping from t = 0", open(procs["plant"][1]).read())
    if stepping:  # the plant's run in wall time: its first step plus the duration
        print("the nodes' warnings and errors from warm-up to the plant's last step, "
              "and the probes' time lost before each:")
        print(fault_episodes([procs[n][1] for n in ("plant", "controller", "recorder")],
                             probe_gaps([path for _, path in probes]), wall0, float(stepping[-1]) + seconds))
    codes = {n: p.returncode for n, (p, _) in procs.items()}
    print("exit codes: " + json.dumps(codes))
    if any(c != 0 for c in codes.values()):
        status = 1
    print("resident memory [MB], start -> end (after warm-up):")
    for n in ("plant", "controller", "recorder"):
        if n in rss0:
            end = rss1.get(n, 0)
            print(f"  {n:10s} {rss0[n] / 1024:7.1f} -> {end / 1024:7.1f}  ({(end - rss0[n]) / 1024:+.1f})")
    print("major page faults after warm-up (pages read back from disk; realtime.lock_memory prevents them): "
          + ", ".join(f"{n} {majflt1[n] - majflt0[n]}" for n in ("plant", "controller", "recorder")
                      if majflt0.get(n) is not None and majflt1.get(n) is not None))
    if "recorder" in rss0:
        print(chunk_index_line(bag, (rss1.get("recorder", 0) - rss0["recorder"]) / 1024))
    print("loop summaries:")
    for n in ("plant", "controller"):
        text = open(procs[n][1], errors="replace").read()
        found = re.findall(r"loop summary: (\{.*\})", text)
        print(f"  {n:10s} {found[-1] if found else '(none)'}")
    moved = {f"{n}.{k}": (faults0[(n, k)], faults1[(n, k)]) for (n, k) in faults0
             if faults1[(n, k)] == faults1[(n, k)] and faults1[(n, k)] != faults0[(n, k)]}
    print("fault counters that moved (warm-up -> end of the plant's run): " + (json.dumps(moved) if moved else "none"))
    rec_text = open(procs["recorder"][1], errors="replace").read()
    done = re.findall(r"bag .* finished: (\d+) messages", rec_text)
    print(f"bag: {done[-1] if done else '?'} messages")
    if not a.out:
        shutil.rmtree(out, ignore_errors=True)
    return status


if __name__ == "__main__":
    sys.exit(main())
