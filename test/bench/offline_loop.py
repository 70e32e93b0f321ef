"""Offline closed loop (rig.run_lockstep) speed, against the loop of earlier commits, same run.

    python test/bench/offline_loop.py [--seconds S] [--quick] [--rounds N]

Each scenario (tmd-run's default disturbance with the linear plant, and with cubic springs; each
also with the force pulses only, the loop without the 400-cosine floor noise)
runs S simulated seconds at 1 kHz in this tree and in checkouts of the baseline commits
(4b0cd3f, the issue's baseline, and the branch point, whose trajectory must be equal bit for
bit), each in its own process, interleaved over N rounds so all see the same machine load.
Prints steps/s (best round), the ratio to the baseline, the SHA-256 of the trajectory
arrays and whether it equals the branch point's. Exit 1 when a trajectory differs.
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


def worker(seconds: float) -> None:
    """Run each scenario in the tree on sys.path; print JSON {scenario: {steps_per_s, sha256}}."""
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
    for name, sc in SCENARIOS.items():
        spent[0] = 0.0
        cfg = config_from_dict({"plant": sc["plant"], "design": sc["design"], "control": CONTROL})
        design = make_design(cfg)
        law = make_law(cfg.control, design.gains)
        steps = int(seconds * 1000)
        rig = Rig(cfg.plant, 1000.0, None if sc.get("no_floor") else make_floor(FLOOR), make_profile(FORCE),
                  actuator=ActuatorModel(force_limit=50.0), seed=7)
        t0 = time.perf_counter()
        r = run_lockstep(rig, law, steps, cfg.control.force_limit)
        dt = time.perf_counter() - t0
        h = hashlib.sha256()
        for a in (r.t, r.x1, r.x2, r.z1, r.u, r.u_applied):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        out[name] = {"steps_per_s": steps / dt, "sha256": h.hexdigest()[:16],
                     "table_us": spent[0] / steps * 1e6 if table else None, "total_us": dt / steps * 1e6,
                     "z1_rms": float(math.sqrt(np.mean(np.asarray(r.z1) ** 2)))}
    print(json.dumps(out))


def checkout(commit: str) -> str:
    """An unpacked tree of ``commit`` under /tmp (made once)."""
    path = f"/tmp/tmd_bench_{commit}"
    if not os.path.isdir(path):
        os.makedirs(path + ".part", exist_ok=True)
        archive = subprocess.run(["git", "-C", ROOT, "archive", commit], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", path + ".part"], input=archive, check=True)
        os.replace(path + ".part", path)
    return path


def run_tree(root: str, seconds: float) -> dict:
    env = {**os.environ, "PYTHONPATH": root}
    p = subprocess.run([sys.executable, os.path.abspath(__file__), "--worker", "--seconds", str(seconds)],
                       cwd=root, env=env, capture_output=True, text=True, timeout=600)
    if p.returncode:
        raise SystemExit(f"benchmark worker in {root} failed:\n{p.stderr}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per scenario (default 10)")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds; the best is shown (default 2)")
    ap.add_argument("--quick", action="store_true", help="5 s, 2 rounds")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.quick:
        a.seconds, a.rounds = 5.0, 2
    if a.worker:
        worker(a.seconds)
        return 0
    print(f"load average at start: {load()}   ({os.cpu_count()} CPUs)")
    trees = {"this tree": ROOT, **{c: checkout(c) for c in BASELINES}}
    best: dict[str, dict] = {}
    for r in range(a.rounds):
        for label, root in trees.items():
            res = run_tree(root, a.seconds)
            for sc, v in res.items():
                b = best.setdefault(label, {}).setdefault(sc, v)
                if v["steps_per_s"] > b["steps_per_s"]:
                    best[label][sc] = v
        print(f"  round {r + 1}/{a.rounds} done (load {load()})", flush=True)
    ok = True
    print(f"\nOffline closed loop, {a.seconds:g} s simulated at 1 kHz per scenario, best of {a.rounds}:\n")
    print("| scenario | tree | steps/s | × 4b0cd3f | target | µs/step: disturbance tables + loop "
          "| trajectory sha256 | = fbda540 |")
    print("|---|---|---|---|---|---|---|---|")
    for sc in SCENARIOS:
        base = best["4b0cd3f"][sc]["steps_per_s"]
        ref = best["fbda540"][sc]["sha256"]
        for label in trees:
            v = best[label][sc]
            same = v["sha256"] == ref
            if label == "this tree" and not same:
                ok = False
            tgt = f"≥ {TARGETS[sc]:,}" if label == "this tree" else ""
            split = (f"{v['table_us']:.1f} + {v['total_us'] - v['table_us']:.1f}" if v.get("table_us") is not None
                     else f"{v['total_us']:.1f} (not split)")
            print(f"| {sc} | {label} | {v['steps_per_s']:,.0f} | {v['steps_per_s'] / base:.1f} | {tgt} | {split} | "
                  f"{v['sha256']} | {'yes' if same else 'NO'} |")
    print("\nThe disturbance tables are the floor noise's 400 cosines (and sines) at each distinct RK4 stage"
          "\ntime, about 2 per step, evaluated by numpy's cos/sin exactly as the scalar formula does (so the"
          "\ntrajectory stays bit-identical); the loop is sample, law, actuator and the written-out RK4.")
    print(f"\nload average at end: {load()}")
    if not ok:
        print("FAIL: this tree's trajectory differs from the branch point's")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
