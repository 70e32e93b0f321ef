"""tmd-analyze on a 60 s bag of every rig topic, and reading that bag, against rosbags and the branch point.

    python test/bench/analyze_speed.py [--seconds S] [--quick] [--bag DIR]

Makes (once, under /tmp) a bag as tmd-run records it: the offline lockstep run of the shipped
scenario (config/controller.yaml + config/plant.yaml) for S simulated seconds at 1 kHz, each
step's relative_displacement, relative_velocity, ground_truth, disturbance_force and
actuator_force encoded with the project's CDR codecs and written with the project's
BagWriter, plus design and 1 Hz diagnostics. Then, in this process, best of 3:

  - rosbags: AnyReader over every message with its per-message deserializer (deserialize_cdr);
  - read_bag: every message's bytes (tmd_control.recording.bag);
  - load: read_bag + the rig topics decoded to arrays (tmd_control.recording.rundata);
  - the same load with the per-message decoders (decode_joint_state / decode_wrench_stamped);

and `tmd-analyze BAG` end to end (a fresh process, imports included) for this tree and for the
branch point fbda540 checked out under /tmp, with the time of each stage of this tree's run.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, ROOT)

from bench_trees import checkout  # noqa: E402 - this folder is on sys.path when run as a script
BASE = "fbda540"


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def best(f, n=3) -> float:
    out = []
    for _ in range(n):
        t = time.perf_counter()
        f()
        out.append(time.perf_counter() - t)
    return min(out)


def make_bag(path: str, seconds: float) -> None:
    """The offline lockstep run of the shipped scenario, recorded as tmd-run records it."""
    from tmd_control.core.controller import active_from_params
    from tmd_control.core.frequency import log_grid
    from tmd_control.core.report import design_json
    from tmd_control.core.params import node_section
    from tmd_control.core.scenario import config_path
    from tmd_control.recording import cdr
    from tmd_control.recording.bag import BagWriter
    from tmd_plant_sim.rig import rig_from_params, run_lockstep
    import yaml

    def flat(d, prefix=""):
        out = {}
        for k, v in d.items():
            out.update(flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v})
        return out

    ctrl = flat(node_section(yaml.safe_load(open(config_path("controller.yaml"))), "tmd_controller"))
    plant = flat(node_section(yaml.safe_load(open(config_path("plant.yaml"))), "tmd_plant_sim"))
    active = active_from_params(ctrl)
    rig = rig_from_params({**plant, "sim.mode": "lockstep"})
    steps = int(seconds * 1000)
    r = run_lockstep(rig, active.law, steps, active.force_limit)
    t0 = 1_700_000_000 * 10**9  # wall-clock stamps, as a realtime run has
    w = BagWriter(path)
    for topic, typ in (("/relative_displacement", "sensor_msgs/msg/JointState"),
                       ("/relative_velocity", "sensor_msgs/msg/JointState"),
                       ("/ground_truth", "sensor_msgs/msg/JointState"),
                       ("/disturbance_force", "geometry_msgs/msg/WrenchStamped"),
                       ("/actuator_force", "geometry_msgs/msg/WrenchStamped"),
                       ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")):
        w.add_topic(topic, typ)
    w.add_topic("/design", "std_msgs/msg/String", latched=True)
    text = json.dumps(design_json(active.design, log_grid(points=100))).encode()
    w.write("/design", cdr.ENCAPSULATION + len(text + b"\0").to_bytes(4, "little") + text + b"\0", t0, t0)
    # an empty DiagnosticArray: stamp 0, frame_id "" (length 1, NUL, padding), no status
    diag = cdr.ENCAPSULATION + bytes(8) + (1).to_bytes(4, "little") + b"\0\0\0\0" + bytes(4)
    names, truth = ("main_mass", "tmd"), ("floor", "main_mass", "tmd")
    m1, m2 = active.design.plant.m1, active.design.plant.m2
    for k in range(steps):
        s = t0 + k * 1_000_000
        x1, x2, p1, p2 = r.state[k]
        v0 = r.v0[k]
        w.write("/relative_displacement", cdr.encode_joint_state(s, names, (x1, x2)), s + 150_000, s + 100_000)
        w.write("/relative_velocity", cdr.encode_joint_state(s, names, (), (p1 / m1 - v0, p2 / m2 - v0)),
                s + 160_000, s + 110_000)
        w.write("/ground_truth", cdr.encode_joint_state(s, truth, (r.z0[k], x1 + r.z0[k], x2 + r.z0[k]),
                                                        (v0, p1 / m1, p2 / m2), (0.0, r.u_applied[k], 0.0)),
                s + 170_000, s + 120_000)
        w.write("/disturbance_force", cdr.encode_wrench_stamped(s, (r.F[k], 0.0, 0.0), frame_id="main_mass"),
                s + 180_000, s + 130_000)
        w.write("/actuator_force", cdr.encode_wrench_stamped(s, (r.u_cmd[k], 0.0, 0.0), frame_id="main_mass"),
                s + 400_000, s + 350_000)
        if k % 1000 == 0:
            w.write("/diagnostics", diag, s + 200_000, s + 190_000)
    w.finish()


def per_message_load(path: str):
    """rundata.load as the branch point decoded: one decode_* call per message."""
    from tmd_control.recording import cdr
    from tmd_control.recording.bag import read_bag

    bag = read_bag(path)
    out = {}
    for topic, msgs in bag.messages.items():
        if topic in ("/relative_displacement", "/relative_velocity", "/ground_truth"):
            out[topic] = [cdr.decode_joint_state(b) for _, _, b in msgs]
        elif topic in ("/actuator_force", "/disturbance_force"):
            out[topic] = [cdr.decode_wrench_stamped(b) for _, _, b in msgs]
    return out


def rosbags_read(path: str) -> int:
    from pathlib import Path

    from rosbags.highlevel import AnyReader

    n = 0
    with AnyReader([Path(path)]) as r:
        for conn, _, raw in r.messages():
            r.deserialize(raw, conn.msgtype)
            n += 1
    return n


def analyze_process(root: str, bag: str, out: str) -> float:
    env = {**os.environ, "PYTHONPATH": root, "MPLBACKEND": "Agg"}
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "tmd_control.tools.analyze", bag, "--out", out],
                       cwd=root, env=env, capture_output=True, text=True, timeout=600)
    dt = time.perf_counter() - t
    if p.returncode:
        raise SystemExit(f"tmd-analyze in {root} failed:\n{p.stderr[-2000:]}")
    return dt


def stages(bag: str, out: str) -> list[tuple[str, float]]:
    """This tree's tmd-analyze, stage by stage (in this process, imports already done)."""
    from tmd_control.recording.rundata import load as load_run
    from tmd_control.tools import analysis_report, analyze as an

    res = []
    t = time.perf_counter()
    run = load_run(bag)
    res.append(("read and decode the bag", time.perf_counter() - t))
    design = an.design_from_json(run.design)
    t = time.perf_counter()
    an.offline_open_loop(run, design)
    res.append(("offline open-loop simulation of the recorded disturbance", time.perf_counter() - t))
    t = time.perf_counter()
    m = an.metrics(run, [])
    res.append(("metrics (includes that simulation again)", time.perf_counter() - t))
    t = time.perf_counter()
    fdata = an.frf(run, design)
    res.append(("FRF estimates and model", time.perf_counter() - t))
    t = time.perf_counter()
    pas = an.passivity(run, design)
    res.append(("passivity", time.perf_counter() - t))
    t = time.perf_counter()
    os.makedirs(out, exist_ok=True)
    files = analysis_report.plots(run, [], fdata, pas, out)
    res.append(("plots (matplotlib PNGs)", time.perf_counter() - t))
    t = time.perf_counter()
    m["frf"] = {k: v.get("agreement") for k, v in (fdata or {}).items() if isinstance(v, dict)}
    m["passivity"] = {k: v for k, v in pas.items() if k != "series"}
    analysis_report.write_report(m, fdata, pas, files, out)
    res.append(("report", time.perf_counter() - t))
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="length of the bag [s] (default 60)")
    ap.add_argument("--quick", action="store_true", help="a 20 s bag")
    ap.add_argument("--bag", help="use this bag instead of making one")
    a = ap.parse_args()
    if a.quick:
        a.seconds = 20.0
    print(f"load average at start: {load()}   ({os.cpu_count()} CPUs)")
    bag = a.bag or f"/tmp/tmd_bench_bag_{a.seconds:g}s"
    if not a.bag and not os.path.exists(os.path.join(bag, "metadata.yaml")):
        t = time.perf_counter()
        make_bag(bag, a.seconds)
        print(f"made {bag} ({time.perf_counter() - t:.1f} s)")
    from tmd_control.recording.bag import read_bag
    from tmd_control.recording.rundata import load as load_run

    n = sum(len(v) for v in read_bag(bag).messages.values())
    size = sum(os.path.getsize(os.path.join(bag, f)) for f in os.listdir(bag)) / 1e6
    print(f"bag: {bag}, {n:,} messages, {size:.1f} MB\n")
    t_rb = best(lambda: rosbags_read(bag), 2)
    t_read = best(lambda: read_bag(bag))
    t_load = best(lambda: load_run(bag))
    t_old = best(lambda: per_message_load(bag), 2)
    print("| reading the bag (in this process, best of 3) | s | µs/message | × faster than rosbags |")
    print("|---|---|---|---|")
    for name, t in (("rosbags AnyReader + deserialize, every message", t_rb),
                    ("read_bag: every message's bytes", t_read),
                    ("load: read_bag + rig topics to arrays (bulk decode)", t_load),
                    ("read_bag + per-message decode_* (the branch point's way)", t_old)):
        print(f"| {name} | {t:.2f} | {t / n * 1e6:.2f} | {t_rb / t:.1f} |")
    print(f"\ntarget: load ≥ 5× faster than rosbags: {'met' if t_rb / t_load >= 5 else 'MISSED'} "
          f"({t_rb / t_load:.1f}×)\n")
    base = checkout(BASE)
    t_new = analyze_process(ROOT, bag, "/tmp/tmd_bench_analysis_new")
    t_base = analyze_process(base, bag, "/tmp/tmd_bench_analysis_base")
    print("| tmd-analyze BAG, end to end (fresh process) | s |")
    print("|---|---|")
    print(f"| this tree | {t_new:.2f} |\n| {BASE} (branch point) | {t_base:.2f} |")
    print(f"\ntarget ≤ 5 s for a 60 s bag: {'met' if t_new <= 5 else 'MISSED'} ({t_base / t_new:.1f}× faster "
          f"than {BASE})\n")
    print("| this tree's tmd-analyze, stage by stage | s |")
    print("|---|---|")
    for name, t in stages(bag, "/tmp/tmd_bench_analysis_stages"):
        print(f"| {name} | {t:.2f} |")
    print(f"\nload average at end: {load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
