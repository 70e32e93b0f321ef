"""Offline closed loop (rig.run_lockstep) speed: the floor noise by its direct sum (before) and
by piecewise Chebyshev interpolation (after), in the same process; and against earlier commits.

    python test/bench/offline_loop.py [--seconds S] [--quick] [--rounds N] [--repeats R]

Each scenario (tmd-run's default disturbance with the linear plant, and with cubic springs; each
also with the force pulses only, the loop without the 400-cosine floor noise) runs S simulated
seconds at 1 kHz. In this tree each noise scenario runs twice in one process: with the noise
evaluated by its defining sum at every time (``SumOfCosines.direct()``, the code of the branch
point: its trajectory must equal fbda540's bit for bit) and by the Chebyshev blocks (the
default; its trajectory is compared with the direct one: max |Δz1| / max |z1|). The baseline
commits (4b0cd3f, the issue's baseline, and fbda540, the trajectory reference) run in their own
processes, interleaved over N rounds so all see the same machine load (this tree's rows R times
a round). Prints steps/s (best run; wall clock, and per CPU second of the process, which a
loaded machine disturbs less), the ratios, the SHA-256 of the trajectory arrays. Exit 1 when the
direct sum's trajectory differs from fbda540's or the Chebyshev one departs from it by more than 1e-12 relative.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))

from bench_trees import checkout  # noqa: E402 - this folder is on sys.path when run as a script
BASELINES = {"4b0cd3f": "issue baseline", "fbda540": "branch point (trajectory reference)"}
TARGETS = {"linear": 50_000, "cubic": 30_000, "linear, pulses only": 50_000, "cubic, pulses only": 30_000}

PLANT = dict(m1=10.0, m2=0.2, k1=10.0, k2=3.0, c1=10.0, c2=2.0, beta1=0.0, beta2=0.0)
SCENARIOS = {
    # tmd-run's default (config/run_default.yaml + controller.yaml): floor noise and force pulses
    "linear": dict(plant=PLANT, design=dict(r1=1.0, r2=0.001, c1a=100.0, c4a=-2.0, k1a=40.0, beta1a=0.0,
                                            use_recommended=False)),
    # the same disturbance with cubic springs (Section 5) and a cubic design (beta1a > 0)
    "cubic": dict(plant={**PLANT, "beta1": 200.0, "beta2": 50.0},
                  design=dict(r1=1.0, r2=0.001, c1a=100.0, c4a=-2.0, k1a=40.0, beta1a=150.0,
                              use_recommended=False)),
}
SCENARIOS["linear, pulses only"] = {**SCENARIOS["linear"], "no_floor": True}  # the loop without the noise
SCENARIOS["cubic, pulses only"] = {**SCENARIOS["cubic"], "no_floor": True}
FLOOR = {"type": "noise", "rms": 0.005, "f_min": 0.2, "f_max": 5.0, "duration": 12.0, "fade_out": 1.0,
         "seed": 7}
FORCE = {"type": "pulse", "amplitude": 20.0, "width": 0.1, "t0": 2.0, "period": 4.0, "count": 3,
         "shape": "half_sine", "seed": 7}
CONTROL = dict(rate_hz=1000.0, delay_steps=1, force_limit=50.0, law="ida_pbc")


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def worker(seconds: float, repeats: int = 1) -> None:
    """Run each scenario in the tree on sys.path; print JSON {row: {steps_per_s, sha256, ...}}.

    In a tree with ``SumOfCosines.direct`` each noise scenario also runs with the direct sum
    (row "<scenario> / direct sum") just before the default evaluation, in this process. Each
    run is repeated ``repeats`` times (a new Rig each time; the same trajectory): the best wall
    clock and the best CPU time are kept.
    """
    import numpy as np

    from tmd_control.core.design import make_design
    from tmd_control.core.law import make_law
    from tmd_control.core.params import config_from_dict
    from tmd_plant_sim.disturbances import make_floor, make_profile
    from tmd_plant_sim.rig import ActuatorModel, Rig, run_lockstep

    from tmd_plant_sim import plant as plant_module

    spent = [0.0]  # time inside the disturbance tables (trees that have them)
    table = getattr(plant_module, "_StepTable", None)
    if table is not None:
        init = table.__init__

        def timed(self, *a, **k):
            t = time.perf_counter()
            init(self, *a, **k)
            spent[0] += time.perf_counter() - t
        table.__init__ = timed
    out = {}
    z1_direct = {}
    for name, sc in SCENARIOS.items():
        floor = None if sc.get("no_floor") else make_floor(FLOOR)
        runs = [(name, floor)]
        if floor is not None and hasattr(floor, "direct"):
            runs.insert(0, (f"{name} / direct sum", floor.direct()))
        for row, fl in runs:
            cfg = config_from_dict({"plant": sc["plant"], "design": sc["design"], "control": CONTROL})
            design = make_design(cfg)
            law = make_law(cfg.control, design.gains)
            steps = int(seconds * 1000)
            dt = dc = math.inf
            for _ in range(repeats):
                if fl is not None:
                    fl = fl.direct() if row.endswith("direct sum") else make_floor(FLOOR)  # no cached blocks
                rig = Rig(cfg.plant, 1000.0, fl, make_profile(FORCE), actuator=ActuatorModel(force_limit=50.0),
                          seed=7)
                spent[0] = 0.0
                t0, c0 = time.perf_counter(), time.process_time()
                r = run_lockstep(rig, law, steps, cfg.control.force_limit)
                wall, dc = time.perf_counter() - t0, min(dc, time.process_time() - c0)
                if wall < dt:
                    dt, tables = wall, spent[0]  # the split of the best run
            h = hashlib.sha256()
            for a in (r.t, r.x1, r.x2, r.z1, r.u_cmd, r.u_applied):
                h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
            z1 = np.asarray(r.z1)
            if row.endswith("direct sum"):
                z1_direct[name] = z1
            dev = (float(np.max(np.abs(z1 - z1_direct[name])) / np.max(np.abs(z1_direct[name])))
                   if name in z1_direct and row == name else None)
            out[row] = {"steps_per_s": steps / dt, "steps_per_cpu_s": steps / dc, "sha256": h.hexdigest()[:16],
                        "table_us": tables / steps * 1e6 if table else None, "total_us": dt / steps * 1e6,
                        "z1_rms": float(math.sqrt(np.mean(z1 ** 2))), "dev_z1": dev}
    print(json.dumps(out))


def run_tree(root: str, seconds: float, repeats: int) -> dict:
    env = {**os.environ, "PYTHONPATH": root}
    p = subprocess.run([sys.executable, os.path.abspath(__file__), "--worker", "--seconds", str(seconds),
                        "--repeats", str(repeats)],
                       cwd=root, env=env, capture_output=True, text=True, timeout=600)
    if p.returncode:
        raise SystemExit(f"benchmark worker in {root} failed:\n{p.stderr}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per scenario (default 10)")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds; the best is shown (default 2)")
    ap.add_argument("--quick", action="store_true", help="5 s, 2 rounds")
    ap.add_argument("--repeats", type=int, default=5, help="runs of this tree's rows per round, best kept "
                    "(default 5; the baseline commits run once per round)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.quick:
        a.seconds, a.rounds = 5.0, 2
    if a.worker:
        worker(a.seconds, a.repeats)
        return 0
    print(f"load average at start: {load()}   ({os.cpu_count()} CPUs)")
    trees = {"this tree": ROOT, **{c: checkout(c) for c in BASELINES}}
    best: dict[str, dict] = {}
    for r in range(a.rounds):
        for label, root in trees.items():
            res = run_tree(root, a.seconds, a.repeats if root == ROOT else 1)
            for sc, v in res.items():
                b = best.setdefault(label, {}).setdefault(sc, v)
                cpu = max(b["steps_per_cpu_s"], v["steps_per_cpu_s"])  # the best of each measure
                if v["steps_per_s"] > b["steps_per_s"]:
                    best[label][sc] = v
                best[label][sc]["steps_per_cpu_s"] = cpu
        print(f"  round {r + 1}/{a.rounds} done (load {load()})", flush=True)
    ok = True
    print(f"\nOffline closed loop, {a.seconds:g} s simulated at 1 kHz per scenario, best of {a.rounds}:\n")
    print("| scenario | tree / floor evaluation | steps/s (wall) | steps/CPU s | × direct sum (wall, CPU) "
          "| × 4b0cd3f | target | µs/step: disturbance tables + loop | trajectory sha256 | = fbda540 "
          "| max abs Δz1 / max abs z1 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for sc in SCENARIOS:
        base = best["4b0cd3f"][sc]["steps_per_s"]
        ref = best["fbda540"][sc]["sha256"]
        rows = [("this tree, direct sum", best["this tree"].get(f"{sc} / direct sum")),
                ("this tree, Chebyshev" if not SCENARIOS[sc].get("no_floor") else "this tree", best["this tree"][sc]),
                *((c, best[c][sc]) for c in BASELINES)]
        direct = rows[0][1]
        for label, v in rows:
            if v is None:
                continue
            same = v["sha256"] == ref
            if label == "this tree, direct sum" or (label == "this tree" and direct is None):
                ok &= same  # the direct sum is the branch point's code: the same floats
            dev = v.get("dev_z1")
            if dev is not None:
                ok &= dev <= 1e-12
            tgt = f"≥ {TARGETS[sc]:,}" if label.startswith("this tree") and not label.endswith("direct sum") else ""
            split = (f"{v['table_us']:.1f} + {v['total_us'] - v['table_us']:.1f}" if v.get("table_us") is not None
                     else f"{v['total_us']:.1f} (not split)")
            cpu = f"{v['steps_per_cpu_s']:,.0f}"
            vs_direct = (f"{v['steps_per_s'] / direct['steps_per_s']:.2f}, "
                         f"{v['steps_per_cpu_s'] / direct['steps_per_cpu_s']:.2f}"
                         if direct and label.startswith("this") else "")
            print(f"| {sc} | {label} | {v['steps_per_s']:,.0f} | {cpu} | {vs_direct} | {v['steps_per_s'] / base:.1f} "
                  f"| {tgt} | {split} | {v['sha256']} | {'yes' if same else 'no'} | "
                  f"{'' if dev is None else f'{dev:.1e}'} |")
    print("\nDirect sum: the floor noise's 400 cosines (and sines) at each distinct RK4 stage time, about 2"
          "\nper step, by numpy's cos/sin, as the branch point does. Chebyshev: the sum and its rate from"
          "\ndegree-32 interpolants on blocks of 0.51 s (the sum at 33 points per block, by angle addition;"
          "\nerror bound 4e-17 of sum |a_i|), a function of t alone, so the ROS lockstep plant computes the"
          "\nsame floats; its trajectory differs from the direct sum's only by rounding. The loop is sample, law,"
          "\nactuator and the written-out RK4.")
    print(f"\nload average at end: {load()}")
    if not ok:
        print("FAIL: the direct sum's trajectory differs from the branch point's, or the Chebyshev one "
              "departs from it by more than 1e-12")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
