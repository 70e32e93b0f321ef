"""tmd-tune's nonlinear stage on Dask: the work units, their run, and the metrics per lane.

A lane is (channel c, realisation r, design g, plant draw q); design 0 is the passive TMD, the
reference of every score. Channels: the scenario's disturbance, and (when it has both) its
floor alone and its force alone, on the same realisation seeds and the same plant draws.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import numpy as np

from tmd_control.core.law import Gains
from tmd_control.core.params import ControlParams
from tmd_control.tools.tune_settings import TuneError
from tmd_plant_sim.tune_work import derive_seed, parse_spec

PASSIVE = Gains(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
METRICS = ("z1_rms", "u_rms", "u_peak", "stroke_peak")


@dataclass(frozen=True)
class Plan:
    """What the stage runs: channels × realisations × (passive + designs) × plant draws."""

    channels: tuple  #: 'scenario' first, then 'floor', 'force' when the scenario has both
    gains: list  #: passive first, then each design's
    draws: list  #: plant draws, nominal first
    realisations: int
    steps: int
    rate_hz: float
    seed: int
    sim_seed: int  #: the scenario's sim.seed: realisation 0 on the nominal plant is what tmd-run plays
    unit_common: dict  #: disturbance specs, sensor, actuator, force limit (the same in every unit)

    @property
    def shape(self) -> tuple[int, int, int, int]:
        return len(self.channels), self.realisations, len(self.gains), len(self.draws)


def channels_of(dist: dict) -> tuple:
    """The channels to run: the scenario, plus each disturbance alone when it has both."""
    has_floor, has_force = (parse_spec(dist.get(k)) not in (None, [], {}) for k in ("floor", "force"))
    if not (has_floor or has_force):
        raise TuneError("the scenario has no floor and no force disturbance: there is nothing to attenuate; "
                        "set tmd_plant_sim.disturbance.floor and/or .force")
    return ("scenario", "floor", "force") if has_floor and has_force else ("scenario",)


def rig_models(sim_sec: dict, ctl: ControlParams):
    """The scenario's sensor and actuator; the actuator delay raised so that sensor + actuator
    delays reach control.delay_steps (the controller's own delay is the rig's here)."""
    from tmd_plant_sim.rig import ActuatorModel, SensorModel

    sensor = SensorModel.from_dict(sim_sec.get("sensor", {}) or {})
    act = dict(sim_sec.get("actuator", {}) or {})  # force_limit 0: none (ActuatorModel.from_dict)
    act["delay_steps"] = max(int(act.get("delay_steps", 0)), ctl.delay_steps - sensor.delay_steps)
    return sensor, ActuatorModel.from_dict(act)


def lane_seed(plan: Plan, r: int, q: int) -> int:
    """Sensor-noise seed of realisation r on draw q: the scenario's own for (0, nominal)."""
    return plan.sim_seed if (r == 0 and q == 0) else derive_seed(plan.seed, r, q)


def make_units(plan: Plan, lanes_per_unit: int) -> list[dict]:
    """Batches of at most lanes_per_unit lanes, each on one channel and one realisation."""
    units = []
    pairs = [(g, q) for g in range(len(plan.gains)) for q in range(len(plan.draws))]
    for channel in plan.channels:
        for r in range(plan.realisations):
            for c0 in range(0, len(pairs), lanes_per_unit):
                chunk = pairs[c0:c0 + lanes_per_unit]
                units.append({
                    "id": len(units), "channel": channel, "lanes": [(channel, r, g, q) for g, q in chunk],
                    "plants": [plan.draws[q] for _, q in chunk], "gains": [plan.gains[g] for g, _ in chunk],
                    "lane_seeds": [lane_seed(plan, r, q) for _, q in chunk], "realisation": r,
                    "seed": plan.seed, "scenario_seed": plan.sim_seed, "rate_hz": plan.rate_hz,
                    "steps": plan.steps, **plan.unit_common})
    return units


def make_client(address: str | None):
    """(client, cluster): the scheduler at ``address``, else a local cluster of one worker per core."""
    from dask.distributed import Client, LocalCluster

    if address:
        try:
            return Client(address, timeout="20s"), None
        except OSError as e:
            raise TuneError(f"--scheduler {address}: cannot connect ({e}); start one with "
                            f"`dask scheduler` and `dask worker {address}`") from None
    n = os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
    return Client(cluster), cluster


def run_units(units: list[dict], client, progress, describe) -> list[dict]:
    """Submit every unit to Dask and collect the results in unit order."""
    from dask.distributed import as_completed

    from tmd_plant_sim.tune_work import run_unit

    futures = client.map(run_unit, units, pure=False)  # unique keys: runs sharing a scheduler never mix
    out = {}
    for i, fut in enumerate(as_completed(futures), 1):
        r = fut.result()
        out[r["id"]] = r
        progress("nonlinear", i, len(units), describe(out))
    return [out[u["id"]] for u in units]


def run(plan: Plan, *, lanes_per_unit: int, scheduler: str | None, progress, describe) -> tuple:
    """(metrics, status, workers, seconds): metrics[k] and status of shape plan.shape."""
    units = make_units(plan, lanes_per_unit)
    client, cluster = make_client(scheduler)
    t0 = time.monotonic()
    try:
        results = run_units(units, client, progress, describe)
        workers = len(client.scheduler_info().get("workers", {}))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    metrics, status = collect(results, plan)
    return metrics, status, workers, time.monotonic() - t0, len(units)


def collect(results: list[dict], plan: Plan) -> tuple[dict, np.ndarray]:
    """Unit results into arrays indexed (channel, realisation, design, draw)."""
    metrics = {k: np.full(plan.shape, np.nan) for k in METRICS}
    status = np.zeros(plan.shape, dtype=int)
    for res in results:
        for j, (channel, r, g, q) in enumerate(res["lanes"]):
            c = plan.channels.index(channel)
            status[c, r, g, q] = res["status"][j]
            for k in METRICS:
                metrics[k][c, r, g, q] = res[k][j]
    return metrics, status


def best_so_far(done: dict, names: list[str]) -> str:
    """Progress text: the design with the lowest worst-so-far scenario z1 against passive."""
    z = {}
    for res in done.values():
        for j, (channel, r, g, q) in enumerate(res["lanes"]):
            if channel == "scenario":
                z[(r, g, q)] = res["z1_rms"][j] if res["status"][j] == 0 else math.nan
    worst = {}
    for (r, g, q), v in z.items():
        ref = z.get((r, 0, q))
        if g and ref is not None:
            worst[g] = max(worst.get(g, -math.inf), 20 * math.log10(v / ref) if v == v else math.inf)
    if not worst:
        return "best so far: —"
    g = min(worst, key=worst.get)
    return f"best so far: {names[g - 1]} {worst[g]:+.2f} dB"
