"""The realtime plant's disturbance tabulation: one block of steps, this tree beside a baseline commit.

    python test/bench/plant_table.py [--baseline COMMIT] [--rounds N]

The default scenario's disturbances (400-cosine floor noise, half-sine force pulses) at 1 kHz:
the time to tabulate one block of 8, 16, 32, 64 and 256 steps (`tmd_plant_sim.plant._StepTable`,
what a realtime tick pays once per block after it published), p50 and max [µs] over N blocks and
per step; the baseline (default d2df188, before the recurrence ran on s and ṡ together) is an
unpacked `git archive` measured in the same run, the two trees alternating round by round. Each
tree also checks its blocks equal the other's float for float (the optimisation changes no value),
and this tree prints the cost of each part of a block, as the realtime plant computes them one
per tick (`PlantIntegrator.prepare`). No ROS.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

from bench_trees import ROOT, checkout

BLOCKS = (8, 16, 32, 64, 256)
#: one round in one tree (argv: root, rounds): each block size's times [s] and the first block's values
ROUND = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
from tmd_control.core.params import PlantParams
from tmd_plant_sim.plant import PlantIntegrator, _StepTable
from tmd_plant_sim.rig import _profile
floor = _profile("{type: noise, rms: 0.005, f_min: 0.2, f_max: 5.0}", 1, True)
force = _profile("{type: pulse, amplitude: 20.0, width: 0.1, period: 5.0, count: 1000, t0: 1.0, "
                 "shape: half_sine}", 1, False)
sim = PlantIntegrator(PlantParams(m1=10, m2=0.2, k1=10, k2=3, c1=10, c2=2), 1e-3, floor, force)
out = {"times": {}, "values": None}
for steps in %r:
    k, ts = 1000, []
    for _ in range(int(sys.argv[2])):
        t0 = time.perf_counter()
        _StepTable(sim, k, steps)
        ts.append(time.perf_counter() - t0)
        k += steps
    out["times"][steps] = ts
tab = _StepTable(sim, 2000, 64)
out["values"] = [tab.F, tab.z0, tab.v0, [[list(s) for s in st] for st in tab.stages]]
if "at_once" in _StepTable.__init__.__code__.co_varnames:  # a tree whose realtime plant tabulates in parts
    parts, k = [], 3000
    for _ in range(int(sys.argv[2])):
        tab, j = _StepTable(sim, k, 64, at_once=False), 0
        while not tab.ready:
            t0 = time.perf_counter()
            tab.advance()
            parts.append((j, time.perf_counter() - t0))
            j += 1
        k += 64
    out["parts"] = parts
print(json.dumps(out))
""" % (BLOCKS,)


def run_round(root: str, rounds: int) -> dict:
    res = subprocess.run([sys.executable, "-c", ROUND, root, str(rounds)], capture_output=True, text=True,
                         timeout=600)
    if res.returncode:
        raise SystemExit(f"{root}: {res.stderr.strip()[-2000:]}")
    return json.loads(res.stdout)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="d2df188")
    ap.add_argument("--rounds", type=int, default=5, help="rounds per tree, alternating (default 5)")
    ap.add_argument("--blocks", type=int, default=200, help="blocks timed per size in each round")
    a = ap.parse_args()
    trees = {"this tree": ROOT, a.baseline: checkout(a.baseline)}
    print(f"load average at start: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    times = {name: {s: [] for s in BLOCKS} for name in trees}
    values, parts = {}, {}
    for _ in range(a.rounds):
        for name, root in trees.items():
            r = run_round(root, a.blocks)
            for s in BLOCKS:
                times[name][s] += r["times"][str(s)]
            values[name] = r["values"]
            for j, t in r.get("parts", []):
                parts.setdefault((name, j), []).append(t)
    same = values["this tree"] == values[a.baseline]
    print(f"one block of disturbances (default scenario, 1 kHz), {a.rounds} x {a.blocks} blocks per size and tree:")
    print("| steps | " + " | ".join(f"{n}: p50 / max [µs] (per step)" for n in trees) + " |")
    print("|---|" + "---|" * len(trees))
    for s in BLOCKS:
        cells = []
        for n in trees:
            ts = sorted(times[n][s])
            p50 = ts[len(ts) // 2] * 1e6
            cells.append(f"{p50:.0f} / {ts[-1] * 1e6:.0f} ({p50 / s:.1f})")
        print(f"| {s} | " + " | ".join(cells) + " |")
    for name in trees:
        js = sorted(j for n, j in parts if n == name)
        if js:
            cells = [f"{sorted(parts[name, j])[len(parts[name, j]) // 2] * 1e6:.0f} / {max(parts[name, j]) * 1e6:.0f}"
                     for j in js]
            print(f"{name}: a 64-step block in the parts a realtime tick computes one at a time, p50 / max [µs]: "
                  + ", ".join(cells))
    print(f"the two trees' 64-step blocks are {'equal float for float' if same else 'DIFFERENT'}")
    print(f"load average at end: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
