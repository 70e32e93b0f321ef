"""tmd-tune's nonlinear stage on Dask: speed-up from 1 to 2 workers and the scheduler's share of the time.

    python test/bench/tune_scaling.py [--units 8] [--lanes 128] [--steps 4000]

The same work units (batches of lanes of the batched rig simulator, as tmd-tune sends them)
run on a LocalCluster of 1 then 2 single-threaded worker processes. Compute time is the sum of
the tasks' compute intervals from Dask's task stream; the rest of workers × wall time is the
overhead share (scheduling, transfer, serialisation, idle workers at the end).
"""
import argparse
import time

import numpy as np
from dask.distributed import Client, LocalCluster, get_task_stream

from tmd_control.core.design import make_design
from tmd_control.core.params import config_from_dict, load_yaml
from tmd_plant_sim.rig import ActuatorModel, SensorModel
from tmd_plant_sim.tune_work import run_unit


def units(n_units, lanes, steps):
    d = make_design(config_from_dict(load_yaml("config/controller.yaml")))
    rng = np.random.default_rng(0)
    out = []
    for u in range(n_units):
        plants = [d.plant] * lanes
        out.append({"id": u, "lanes": list(range(lanes)), "plants": plants, "gains": [d.gains] * lanes,
                    "lane_seeds": rng.integers(0, 2 ** 31, lanes).tolist(),
                    "floor": "{type: noise, rms: 0.005, f_min: 0.2, f_max: 5.0}",
                    "force": "{type: pulse, amplitude: 20.0, width: 0.1, t0: 1.0, shape: half_sine}",
                    "scenario_seed": 7, "realisation": u % 3, "seed": 0, "rate_hz": 1000.0, "steps": steps,
                    "sensor": SensorModel(), "actuator": ActuatorModel(delay_steps=1), "force_limit": 200.0})
    return out


def run(n_workers, work):
    with LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            Client(cl) as c:
        c.submit(sum, [1]).result()  # workers up
        with get_task_stream(c) as ts:
            t0 = time.perf_counter()
            res = c.gather(c.map(run_unit, work, pure=False))
            wall = time.perf_counter() - t0
        compute = sum(s["stop"] - s["start"] for t in ts.data for s in t["startstops"] if s["action"] == "compute")
    return wall, compute, res


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--units", type=int, default=8)
    ap.add_argument("--lanes", type=int, default=128)
    ap.add_argument("--steps", type=int, default=4000)
    a = ap.parse_args()
    work = units(a.units, a.lanes, a.steps)
    lane_steps = a.units * a.lanes * a.steps
    rows = {}
    for n in (1, 2):
        wall, compute, res = run(n, work)
        rows[n] = (wall, res)
        share = 1 - compute / (wall * n)
        print(f"{n} worker(s): {wall:6.2f} s wall, {lane_steps / wall:12,.0f} lane-steps/s, "
              f"compute {compute:6.2f} s, scheduler/overhead share {100 * share:4.1f} %")
    same = all(np.array_equal(x["z1_rms"], y["z1_rms"]) for x, y in zip(rows[1][1], rows[2][1]))
    print(f"speed-up 1 -> 2 workers: {rows[1][0] / rows[2][0]:.2f}x (results identical: {same})")


if __name__ == "__main__":
    main()
