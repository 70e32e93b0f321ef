"""Lockstep through ROS (plant and controller processes): simulated steps per second, against the branch point.

    python test/bench/lockstep_rate.py [--seconds S] [--quick] [--recorder]

For this tree and for the branch point fbda540 (checked out under /tmp), the controller is
started in lockstep, then the plant in lockstep for a short run (1 s simulated) and for a
long one (1 + S s); steps/s = the extra steps / the extra wall time of the plant process,
so start-up and connection cancel. Shipped config (config/plant.yaml, config/controller.yaml).
``--recorder`` also runs a recorder (``time:=sim``, the plant with ``sim.wait_for_recorder``)
as ``tmd-run`` does, and prints how many of the steps each bag holds (a lockstep bag must
hold every one).
Set ROS_DOMAIN_ID to keep other ROS processes out. The trajectory's equality with the
offline run is test_recording.py::test_lockstep_recording_loses_nothing_and_the_run_equals_offline_simulation.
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
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))

from bench_trees import checkout  # noqa: E402 - this folder is on sys.path when run as a script
BASE = "fbda540"
TARGET = 2500
PHASES: dict[str, dict] = {}  #: the plant's own lockstep summary of its last run, by tree
RECORDED: dict[str, list[str]] = {}  #: per tree, "recorded/steps" of /ground_truth for each run (--recorder)


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def stop(p: subprocess.Popen) -> str:
    """SIGINT a node's process group, wait for it (SIGKILL after 10 s); its output."""
    os.killpg(p.pid, signal.SIGINT)
    try:
        out, _ = p.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, _ = p.communicate()
    return out or ""


def plant_wall_time(root: str, seconds: float, recorder: bool = False) -> float:
    """Wall time of one lockstep plant process for ``seconds`` simulated, the controller (and
    the recorder) already up."""
    env = {**os.environ, "PYTHONPATH": root}
    py = [sys.executable, "-c"]
    ctrl_cmd = "from tmd_control.ros.controller_node import main; main()"
    plant_cmd = "from tmd_plant_sim.node import main; main()"
    rec = None
    plant_extra = []
    if recorder:
        bag = tempfile.mkdtemp(prefix="tmd_bench_bag_")
        rec = subprocess.Popen(py + ["from tmd_control.ros.recorder_node import main; main()", "--ros-args",
                                     "-p", f"out:={bag}/bag", "-p", "time:=sim"], cwd=root, env=env,
                               start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        for line in rec.stdout:
            if "ready" in line:
                break
        plant_extra = ["-p", "sim.wait_for_recorder:=true"]
    ctrl = subprocess.Popen(py + [ctrl_cmd, "--ros-args", "--params-file", f"{root}/config/controller.yaml",
                                  "-p", "control.mode:=lockstep"], cwd=root, env=env, start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        for line in ctrl.stdout:  # wait until it is configured and active
            if "design valid" in line:
                break
        time.sleep(0.5)
        t = time.perf_counter()
        p = subprocess.run(py + [plant_cmd, "--ros-args", "--params-file", f"{root}/config/plant.yaml",
                                 "-p", "sim.mode:=lockstep", "-p", f"sim.duration:={seconds}", *plant_extra],
                           cwd=root, env=env, capture_output=True, text=True, timeout=600)
        dt = time.perf_counter() - t
        found = re.findall(r"lockstep summary: (\{.*\})", p.stdout + p.stderr)
        if found:
            PHASES[root] = json.loads(found[-1])
        if p.returncode or " 0 missed commands" not in p.stdout + p.stderr:
            raise SystemExit(f"lockstep plant in {root} failed or missed commands:\n{(p.stdout + p.stderr)[-2000:]}")
        return dt
    finally:
        stop(ctrl)
        if rec is not None:
            counts = re.findall(r"finished: \d+ messages (\{.*\})", stop(rec))
            truth = json.loads(counts[-1].replace("'", '"')).get("/ground_truth", 0) if counts else 0
            RECORDED.setdefault(root, []).append(f"{truth}/{round(seconds * 1000)}")
            shutil.rmtree(bag, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds of the long run (default 10)")
    ap.add_argument("--rounds", type=int, default=2, help="runs of each length; the fastest counts (default 2)")
    ap.add_argument("--quick", action="store_true", help="4 s, one round")
    ap.add_argument("--recorder", action="store_true", help="also record each run (time:=sim), as tmd-run does")
    a = ap.parse_args()
    if a.quick:
        a.seconds, a.rounds = 4.0, 1
    print(f"load average at start: {load()}   ({os.cpu_count()} CPUs, ROS_DOMAIN_ID="
          f"{os.environ.get('ROS_DOMAIN_ID', 'unset')})")
    rows = []
    for label, root in (("this tree", ROOT), (BASE, checkout(BASE))):
        short = min(plant_wall_time(root, 1.0, a.recorder) for _ in range(a.rounds))
        long = min(plant_wall_time(root, 1.0 + a.seconds, a.recorder) for _ in range(a.rounds))
        rate = a.seconds * 1000 / (long - short)
        rows.append((label, short, long, rate))
        print(f"  {label}: {short:.2f} s for 1 s, {long:.2f} s for {1 + a.seconds:g} s (load {load()})", flush=True)
    what = "plant + controller + recorder" if a.recorder else "plant + controller"
    print(f"\nLockstep through ROS, {what}, 1 kHz, {a.seconds:g} s simulated:\n")
    print("| tree | simulated steps/s | × real time | ×", BASE, "| target |")
    print("|---|---|---|---|---|")
    base = rows[-1][3]
    for label, _, _, rate in rows:
        print(f"| {label} | {rate:,.0f} | {rate / 1000:.2f} | {rate / base:.1f} | "
              f"{'≥ 2,500' if label == 'this tree' else ''} |")
    if a.recorder:
        print("\nSteps in each bag (/ground_truth recorded / steps run):")
        for label, root in (("this tree", ROOT), (BASE, checkout(BASE))):
            print(f"  {label}: {', '.join(RECORDED.get(root, []))}")
    ph = PHASES.get(ROOT)
    if ph:
        print(f"\nThis tree's plant, its last run: {ph['steps']} steps in {ph['wall_s']} s of stepping "
              f"({ph['steps_per_s']:,.0f} steps/s); per step p50 / p99 [µs]:")
        if "recorder_waits" in ph:
            print(f"  held for the recorder: {ph['recorder_waits']} steps, {ph['recorder_wait_s']} s in all")
        for p in ("recorder", "publish", "wait", "advance"):
            if p + "_p50_us" not in ph:
                continue
            print(f"  {p:8s} {ph.get(p + '_p50_us', 0):8.1f} / {ph.get(p + '_p99_us', 0):8.1f}"
                  + ("   (held until the recorder caught up: sim.recorder_lag)" if p == "recorder" else
                     "   (five messages: clock, sensors, truth, F)" if p == "publish" else
                     "   (controller: wake, take, decode, law, publish; plant: wake, take)" if p == "wait" else ""))
    print(f"\nload average at end: {load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
