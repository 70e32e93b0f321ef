"""Benchmark: `tmd-design config/controller.yaml --json` end to end, its parts, and the batched
margins against one-at-a-time eigenvalue problems (same process).

Run: python test/bench/design_time.py. Prints seconds and the batched/unbatched ratio.
"""
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import time

import numpy as np

from tmd_control.core import iss, model, robustness as rob
from tmd_control.core.frequency import log_grid
from tmd_control.core.report import design_json, load_design
from tmd_control.core.sampled import loop_matrix, spectral_radius, zoh_discretise

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONFIG = os.path.join(ROOT, "config", "controller.yaml")


def best(f, n=5):
    times = []
    for _ in range(n):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return min(times), statistics.median(times)


def end_to_end():
    subprocess.run([sys.executable, "-m", "tmd_control.tools.design", CONFIG, "--json"], check=True,
                   stdout=subprocess.DEVNULL)


def imports_only():
    subprocess.run([sys.executable, "-c", "import tmd_control.tools.design"], check=True)


D = load_design(CONFIG)
Kx = D.kx()[0]
loop = rob.Loop(D.plant, D.control, rob.measurement_row(D.plant, Kx))
factors = np.random.default_rng(0).uniform(0.5, 1.5, (1000, 6))


def unbatched():
    for f in factors:
        p = dataclasses.replace(D.plant, **{k: getattr(D.plant, k) * v for k, v in zip(rob.PARAMS, f)})
        K, _ = model.law_state_gain(p, D.control, D.gains)
        A, b, _ = model.plant_matrices(p)
        Ad, bd = zoh_discretise(A, b, 1.0 / D.control.rate_hz)
        spectral_radius(loop_matrix(Ad, bd, K, D.control.delay_steps))


omega = log_grid(points=400)
res = {
    "tmd_design_json_end_to_end_s": best(end_to_end),
    "python_start_and_imports_only_s": best(imports_only),
    "make_design_s": best(lambda: load_design(CONFIG)),
    "iss_certificate_s": best(lambda: iss.certificate(D.plant, D.derived)),
    "peak_to_peak_s": best(lambda: iss.peak_to_peak_gains(D.plant, D.derived)),
    "robustness_full_s": best(lambda: rob.robustness(D.plant, D.control, Kx)),
    "robustness_quick_s": best(lambda: rob.robustness(D.plant, D.control, Kx, quick=True)),
    "design_json_400_points_s": best(lambda: design_json(D, omega)),
    "design_json_node_s": best(lambda: design_json(D, log_grid(points=100), quick=True)),
    "sampled_margin_1000_batched_s": best(lambda: loop.margin(factors, "sampled")),
    "sampled_margin_1000_one_by_one_s": best(unbatched, 3),
}
out = {k: {"min": round(v[0], 4), "median": round(v[1], 4)} for k, v in res.items()}
out["end_to_end_over_imports_only"] = round(res["tmd_design_json_end_to_end_s"][0]
                                            / res["python_start_and_imports_only_s"][0], 2)
out["batched_over_one_by_one"] = round(res["sampled_margin_1000_batched_s"][0]
                                       / res["sampled_margin_1000_one_by_one_s"][0], 3)
print(json.dumps(out, indent=1))
