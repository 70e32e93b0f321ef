"""One work unit of tmd-tune's nonlinear stage: a batch of lanes on one disturbance realisation (no ROS).

A unit is a plain dict (picklable, so a Dask worker on another machine can run it):
plants and gains per lane, the scenario's disturbance specs with the realisation's seed and
the channel (both disturbances, or one of them alone),
the sensor-noise seed per lane, the loop settings. :func:`run_unit` builds the profiles and
runs :func:`tmd_plant_sim.batch.simulate_batch`; the result depends on the unit only.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import yaml

from tmd_plant_sim.batch import simulate_batch
from tmd_plant_sim.disturbances import make_floor, make_profile

CHANNELS = ("scenario", "floor", "force")  #: the disturbance a unit plays: both, the floor's, the force's


def parse_spec(spec: Any) -> Any:
    """A disturbance parameter as the plant node takes it: YAML text, a dict, a list or None."""
    if isinstance(spec, str):
        return yaml.safe_load(spec) if spec.strip() else None
    return spec


def seeded(spec: Any, seed: int, override: bool) -> Any:
    """The spec with ``seed`` filled in (as the plant node does) or, with override, replaced."""
    def one(s):
        if not isinstance(s, dict):
            return s
        return {**s, "seed": seed} if override else {"seed": seed, **s}
    return [one(s) for s in spec] if isinstance(spec, list) else one(spec)


def derive_seed(*keys: int) -> int:
    """A seed in [0, 2^31) drawn from SeedSequence(keys): the one derivation of every seed the tuner makes."""
    return int(np.random.SeedSequence(list(keys)).generate_state(1)[0] % (2 ** 31))


def realisation(floor_spec: Any, force_spec: Any, scenario_seed: int, r: int, seed: int):
    """(floor, force) profiles of realisation r: r = 0 is the scenario's own disturbance
    (what tmd-run plays); r > 0 reseeds every random profile from (seed, r)."""
    if r == 0:
        s, override = scenario_seed, False
    else:
        s, override = derive_seed(seed, r), True
    floor = make_floor(seeded(parse_spec(floor_spec), s, override))
    force = make_profile(seeded(parse_spec(force_spec), s, override))
    return floor, force


def run_unit(unit: dict) -> dict:
    """Simulate the unit's lanes; returns its id, lane ids and per-lane metrics.

    ``channel`` (default 'scenario') plays both disturbances, 'floor' the floor's alone, 'force'
    the force's alone, of the same realisation.
    """
    channel = unit.get("channel", "scenario")
    if channel not in CHANNELS:
        raise ValueError(f"unit channel {channel!r}: expected one of {CHANNELS}")
    floor, force = realisation(unit["floor"] if channel != "force" else None,
                               unit["force"] if channel != "floor" else None,
                               unit["scenario_seed"], unit["realisation"], unit["seed"])
    r = simulate_batch(unit["plants"], unit["gains"], unit["rate_hz"], unit["steps"], floors=[floor],
                       forces=[force], realisation=np.zeros(len(unit["plants"]), dtype=int),
                       seeds=unit["lane_seeds"], sensor=unit["sensor"], actuator=unit["actuator"],
                       force_limit=unit["force_limit"], metrics_from=unit.get("metrics_from", 0))
    return {"id": unit["id"], "lanes": unit["lanes"], "status": r.status, "z1_rms": r.z1_rms,
            "u_rms": r.u_rms, "u_peak": r.u_peak, "stroke_peak": r.stroke_peak}
