"""Benchmark: per-call cost of the control law against an empty call (same process).

Run: python test/bench/law_cost.py. Prints µs per call and the ratio to a no-op call.
"""
import json
import timeit

from tmd_control.core.design import make_design
from tmd_control.core.law import ida_pbc_force, saturate
from tmd_control.core.params import config_from_dict

cfg = config_from_dict({"plant": dict(m1=10, m2=0.2, k1=10, k2=3, c1=10, c2=2, beta1=5.0, beta2=2.0),
                        "design": dict(r1=1, r2=1e-3, c1a=50, beta1a=5.0), "control": {}})
g = make_design(cfg, check_sampled=False).gains


def noop(x1, x2, v1, v2, g):
    return 0.0


def tick():
    return saturate(ida_pbc_force(0.01, 0.02, -0.1, 0.3, g), 200.0)


n = 200_000
base = min(timeit.repeat(lambda: noop(0.01, 0.02, -0.1, 0.3, g), number=n, repeat=5)) / n * 1e6
law = min(timeit.repeat(lambda: ida_pbc_force(0.01, 0.02, -0.1, 0.3, g), number=n, repeat=5)) / n * 1e6
full = min(timeit.repeat(tick, number=n, repeat=5)) / n * 1e6
print(json.dumps({"noop_us": round(base, 3), "law_us": round(law, 3), "law_plus_saturate_us": round(full, 3),
                  "law_over_noop": round(law / base, 2)}))
