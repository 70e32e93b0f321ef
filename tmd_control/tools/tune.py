"""tmd-tune: robust search of the free design parameters (r1, r2, c1a, c4a, k1a), on Dask.

    tmd-tune [SCENARIO.yaml] [--uncertainty P | --plant-from ident.json] [--budget N] [--seed S]
             [--scheduler tcp://HOST:8786] [--out DIR]

SCENARIO.yaml is tmd-run's scenario (without it, tmd-run's embedded default); an optional
section ``tmd_tune: {ros__parameters: {...}}`` sets the constraints (force_rms_max,
force_peak_max, stroke_max), uncertainty, delay_margin, bounds and the stage sizes.
Stage 1 (linear, in this process): N Sobol candidates through every design check, the
sampled loop at control.rate_hz with control.delay_steps .. + delay_margin, stability on
every vertex of the uncertainty box, and the sampled FRF cost. Stage 2 (nonlinear, on Dask):
the front's finalists, the shipped default and the paper's design on the batched rig
simulator over disturbance realisations × plant draws, ranked by the 95th percentile (or
worst) of the z1 RMS against the passive TMD. Writes DIR/tuned.yaml, DIR/report.md,
DIR/front.png, DIR/result.json and DIR/scenario.yaml (the scenario with the tuned design,
for tmd-run). Same seed, same result, local or remote.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import asdict

import numpy as np
import yaml

from tmd_control.core import tuning
from tmd_control.core.design import make_design
from tmd_control.core.law import Gains
from tmd_control.core.params import Config, ControlParams, DesignParams, ParameterError, config_from_dict
from tmd_control.tools import cli

HERE = os.path.dirname(os.path.abspath(__file__))
PAPER_DESIGN = DesignParams(r1=1.0, r2=1e-4, c1a=500.0, use_recommended=True)  #: Section 4.4 (config/paper_k2_3.yaml)
DEFAULTS = {  # tmd_tune.ros__parameters, documented in README "Tuning a design"
    "uncertainty": 20.0,  # ± % on m1, m2, k1, k2, c1, c2
    "delay_margin": 2,  # extra delay samples the nominal sampled loop must tolerate
    "force_rms_max": math.inf, "force_peak_max": math.inf, "stroke_max": math.inf,
    "budget": 8000, "finalists": 24, "realisations": 4, "draws": 8, "rank": "p95",
    "use_recommended": False, "lanes_per_unit": 128, "duration": None,
    "force_band": [0.05, 20.0], "floor_band": None,  # Hz; floor_band default: the floor noise's f_min..f_max
    "bounds": {},
}


class TuneError(RuntimeError):
    pass


def load_scenario(path: str | None) -> tuple[str, dict]:
    from tmd_control.core.scenario import by_node_name, default_scenario

    try:
        text = open(path, encoding="utf-8").read() if path else yaml.safe_dump(default_scenario(), sort_keys=False)
        doc = by_node_name(yaml.safe_load(text), path or "default scenario", ("tmd_tune",))
    except (OSError, yaml.YAMLError, ParameterError) as e:
        raise TuneError(f"scenario {path!r} unusable: {e}") from None
    missing = [n for n in ("tmd_controller", "tmd_plant_sim") if n not in (doc or {})]
    if missing:
        raise TuneError(f"scenario {path or '(default)'}: no section(s) {missing}; the format is tmd-run's "
                        f"(see tmd-run's default scenario or config/*.yaml)")
    return text, doc


def settings(doc: dict, args) -> dict:
    s = dict(DEFAULTS)
    s.update(((doc.get("tmd_tune") or {}).get("ros__parameters") or {}))
    unknown = sorted(set(s) - set(DEFAULTS))
    if unknown:
        raise TuneError(f"tmd_tune: unknown setting(s) {unknown}; allowed are {sorted(DEFAULTS)}")
    for k in ("budget", "uncertainty"):
        if getattr(args, k) is not None:
            s[k] = getattr(args, k)
    for k in ("force_rms_max", "force_peak_max", "stroke_max"):
        v = s[k]
        s[k] = math.inf if v in (None, 0, 0.0) else float(v)
    if s["rank"] not in ("p95", "worst"):
        raise TuneError(f"tmd_tune.rank = {s['rank']!r}: expected p95 or worst")
    for k in ("budget", "finalists", "realisations", "draws", "lanes_per_unit", "delay_margin"):
        if not isinstance(s[k], int) or s[k] < (0 if k == "delay_margin" else 1):
            raise TuneError(f"tmd_tune.{k} = {s[k]!r}: expected a whole number >= {0 if k == 'delay_margin' else 1}")
    return s


class Progress:
    """One line per update: stage, done / total, best so far, time left (estimated)."""

    def __init__(self, quiet: bool = False):
        self.quiet = quiet
        self.t0 = time.monotonic()

    def __call__(self, stage: str, done: int, total: int, best: str = "") -> None:
        if self.quiet:
            return
        el = time.monotonic() - self.t0
        left = el / done * (total - done) if done else math.nan
        print(f"  [{stage}] {done}/{total}  {best}  elapsed {el:5.1f} s, left ~{left:5.1f} s", flush=True)

    def restart(self):
        self.t0 = time.monotonic()


def make_client(address: str | None):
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


def run_units(units: list[dict], client, progress: Progress, describe) -> list[dict]:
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


def tune(scenario_path: str | None, *, uncertainty=None, plant_from=None, budget=None, seed=0, scheduler=None,
         out="tune_out", quiet=False) -> dict:
    """The whole search; returns the result.json object (also written to ``out``)."""
    text, doc = load_scenario(scenario_path)
    args = argparse.Namespace(budget=budget, uncertainty=uncertainty)
    s = settings(doc, args)
    try:
        cfg = config_from_dict(doc["tmd_controller"]["ros__parameters"])
    except ParameterError as e:
        raise TuneError(f"scenario tmd_controller: {e}") from None
    ctl = cfg.control
    sim_sec = doc["tmd_plant_sim"]["ros__parameters"]
    if plant_from:
        try:
            with open(plant_from, encoding="utf-8") as f:
                box = tuning.plant_from_identification(json.load(f), cfg.plant)
        except (OSError, json.JSONDecodeError) as e:
            raise TuneError(f"--plant-from {plant_from}: {e}") from None
    else:
        box = tuning.Box.percent(cfg.plant, float(s["uncertainty"]))
    plant = box.nominal
    prog = Progress(quiet)
    dist = sim_sec.get("disturbance", {}) or {}
    from tmd_plant_sim.tune_work import parse_spec
    floor_spec = parse_spec(dist.get("floor"))
    floor_band = s["floor_band"] or _noise_band(floor_spec) or (0.2, 5.0)
    spectra = tuning.Spectra(tuple(s["force_band"]), tuple(floor_band))
    # ---- stage 1: linear
    log = (lambda *a: None) if quiet else print
    log(f"tmd-tune: stage 1 (linear): {s['budget']} candidates at {ctl.rate_hz:g} Hz, delay {ctl.delay_steps} "
        f"(+{s['delay_margin']} margin), box {box.source} ({len(box.vertices())} vertices), seed {seed}")
    cand = tuning.sample_candidates(s["budget"], plant, seed, _bounds(s["bounds"]), bool(s["use_recommended"]),
                                    cfg.design.beta1a)
    refs = {"default": cfg.design, "paper": PAPER_DESIGN}
    t_lin = time.monotonic()
    st = tuning.evaluate_linear(plant, cand, ctl.rate_hz, ctl.delay_steps, s["delay_margin"], box, spectra,
                                progress=lambda d, n, b: prog("linear", d, n, f"best ½(floor+force) {b:+.2f} dB"))
    t_lin = time.monotonic() - t_lin
    ref_st = tuning.evaluate_linear(plant, tuning.Candidates.of(list(refs.values()), plant), ctl.rate_hz,
                                    ctl.delay_steps, s["delay_margin"], box, spectra)
    n_feas = int(st.feasible.sum())
    log(f"tmd-tune: {n_feas} of {len(cand)} candidates feasible, front of {len(st.front)}, "
        f"{len(cand) / max(t_lin, 1e-9):,.0f} candidates/s")
    fin = tuning.pick_finalists(st, s["finalists"])
    designs = [("candidate", int(i), cand.design(int(i))) for i in fin]
    designs += [(name, -1, d) for name, d in refs.items()]
    checked = []
    for _kind, _i, dp in designs:
        d = make_design(Config(plant, dp, ctl))
        checked.append(d)
    # ---- stage 2: nonlinear on Dask
    rate = float(ctl.rate_hz)
    duration = float(s["duration"] or (sim_sec.get("sim", {}) or {}).get("duration") or 10.0)
    steps = int(round(duration * rate))
    from tmd_plant_sim.rig import ActuatorModel, SensorModel
    sensor = SensorModel.from_dict(sim_sec.get("sensor", {}) or {})
    act = dict(sim_sec.get("actuator", {}) or {})  # force_limit 0: none (ActuatorModel.from_dict)
    act["delay_steps"] = max(int(act.get("delay_steps", 0)), ctl.delay_steps - sensor.delay_steps)
    actuator = ActuatorModel.from_dict(act)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7]))
    draws = box.draws(s["draws"], rng)
    R, D = s["realisations"], len(draws)
    passive = Gains(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    lane_gains = [passive] + [d.gains for d in checked]  # design 0 is the passive TMD, the reference
    sim_seed = int((sim_sec.get("sim", {}) or {}).get("seed", 0))
    units, uid = [], 0
    lanes_all = [(g, q) for g in range(len(lane_gains)) for q in range(D)]
    per = s["lanes_per_unit"]
    for r in range(R):
        for c0 in range(0, len(lanes_all), per):
            chunk = lanes_all[c0:c0 + per]
            units.append({
                "id": uid, "lanes": [(r, g, q) for g, q in chunk],
                "plants": [draws[q] for _, q in chunk], "gains": [lane_gains[g] for g, _ in chunk],
                "lane_seeds": [sim_seed if (r == 0 and q == 0) else
                               int(np.random.SeedSequence([seed, r, q]).generate_state(1)[0] % 2 ** 31) for _, q in chunk],
                "floor": dist.get("floor"), "force": dist.get("force"), "scenario_seed": sim_seed,
                "realisation": r, "seed": seed, "rate_hz": rate, "steps": steps, "sensor": sensor,
                "actuator": actuator, "force_limit": float(ctl.force_limit)})
            uid += 1
    n_lanes = R * len(lanes_all)
    log(f"tmd-tune: stage 2 (nonlinear): {len(checked)} designs + passive × {R} realisations × {D} plant draws "
        f"= {n_lanes} lanes of {steps} steps in {len(units)} units on "
        f"{'the scheduler ' + scheduler if scheduler else 'a local Dask cluster'}")
    client, cluster = make_client(scheduler)
    t_nl = time.monotonic()
    prog.restart()
    try:
        results = run_units(units, client, prog, lambda done: _best_so_far(done, designs))
        workers = len(client.scheduler_info().get("workers", {}))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    t_nl = time.monotonic() - t_nl
    G = len(lane_gains)
    M = {k: np.full((G, R, D), np.nan) for k in ("z1_rms", "u_rms", "u_peak", "stroke_peak")}
    status = np.zeros((G, R, D), dtype=int)
    for res in results:
        for j, (r, g, q) in enumerate(res["lanes"]):
            status[g, r, q] = res["status"][j]
            for k in M:
                M[k][g, r, q] = res[k][j]
    att = 20 * np.log10(M["z1_rms"][1:] / M["z1_rms"][:1])  # (designs, R, D) dB against passive
    att = att.reshape(len(checked), R * D)
    ok_lin = np.array([d.valid for d in checked])
    ok_run = np.all(status[1:] == 0, axis=(1, 2))
    worst = {k: np.nanmax(M[k][1:], axis=(1, 2)) for k in M}
    ok_con = ((worst["u_rms"] <= s["force_rms_max"]) & (worst["u_peak"] <= s["force_peak_max"])
              & (worst["stroke_peak"] <= s["stroke_max"]))
    n_fin = len(fin)
    ok_robust = np.concatenate([st.feasible[fin], ref_st.feasible])
    feasible = ok_lin & ok_run & ok_con & ok_robust
    score = tuning.rank_nonlinear(att, feasible, s["rank"])
    best = int(np.argmin(score))
    if not math.isfinite(score[best]):
        raise TuneError("no design met every constraint on the nonlinear stage; relax tmd_tune's force_rms_max, "
                        "force_peak_max or stroke_max, or the uncertainty")
    rows = []
    for j, (kind, i, dp) in enumerate(designs):
        rows.append({
            "name": kind if kind != "candidate" else f"candidate {i}", "index": i,
            "design": {**asdict(dp), "c4a": checked[j].derived.c4a, "k1a": checked[j].derived.k1a,
                       "use_recommended": False},
            "feasible": bool(feasible[j]), "valid": bool(ok_lin[j]), "robust_linear": bool(ok_robust[j]),
            "ran": bool(ok_run[j]), "constraints": bool(ok_con[j]),
            "score_db": float(score[j]) if math.isfinite(score[j]) else None,
            "z1_db_p95": _f(np.percentile(att[j], 95)), "z1_db_worst": _f(np.max(att[j])),
            "z1_db_median": _f(np.median(att[j])), "z1_db_scenario": _f(att[j, 0]),
            "force_rms_worst": _f(worst["u_rms"][j]), "force_peak_worst": _f(worst["u_peak"][j]),
            "stroke_worst": _f(worst["stroke_peak"][j]),
            "linear_floor_db": _f(np.concatenate([st.floor_db[fin], ref_st.floor_db])[j]),
            "linear_force_db": _f(np.concatenate([st.force_db[fin], ref_st.force_db])[j]),
            "radius": _f(checked[j].sampled.spectral_radius) if checked[j].sampled else None,
            "max_stable_delay": checked[j].sampled.max_stable_delay_steps if checked[j].sampled else None,
            "radius_box": _f(np.concatenate([st.radius_box[fin], ref_st.radius_box])[j]),
        })
    result = {
        "seed": seed, "scenario": scenario_path or "(tmd-run default)", "box": box.source,
        "box_lo": box.lo, "box_hi": box.hi, "nominal": asdict(plant), "settings": _jsonable(s),
        "rate_hz": rate, "delay_steps": ctl.delay_steps, "steps": steps, "realisations": R, "draws": D,
        "candidates": len(cand), "feasible": n_feas, "front": len(st.front), "finalists": n_fin,
        "chosen": rows[best]["name"], "designs": rows, "workers": workers,
        "time_linear_s": round(t_lin, 2), "time_nonlinear_s": round(t_nl, 2), "lanes": n_lanes,
        "lane_steps": n_lanes * steps,
    }
    os.makedirs(out, exist_ok=True)
    write_tuned(os.path.join(out, "tuned.yaml"), plant, designs[best][2], checked[best], ctl, rows[best], result)
    write_scenario(os.path.join(out, "scenario.yaml"), doc, os.path.join(out, "tuned.yaml"))
    plot_front(os.path.join(out, "front.png"), st, fin, ref_st, best, n_fin)
    with open(os.path.join(out, "result.json"), "w", encoding="utf-8") as f:
        json.dump(result, f, indent=1)
    write_report(os.path.join(out, "report.md"), result, rows, best, n_fin)
    return result


def _best_so_far(done: dict, designs) -> str:
    """Progress text: the design with the lowest worst-so-far z1 against passive, over the runs done."""
    z = {}
    for res in done.values():
        for j, lane in enumerate(res["lanes"]):
            z[tuple(lane)] = res["z1_rms"][j] if res["status"][j] == 0 else math.nan
    worst = {}
    for (r, g, q), v in z.items():
        ref = z.get((r, 0, q))
        if g and ref is not None:
            worst[g] = max(worst.get(g, -math.inf), 20 * math.log10(v / ref) if v == v else math.inf)
    if not worst:
        return "best so far: —"
    g = min(worst, key=worst.get)
    kind, i, _ = designs[g - 1]
    return f"best so far: {kind if kind != 'candidate' else f'candidate {i}'} {worst[g]:+.2f} dB"


def _f(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _jsonable(s: dict) -> dict:
    return {k: (None if isinstance(v, float) and math.isinf(v) else v) for k, v in s.items()}


def _noise_band(spec):
    for p in spec if isinstance(spec, list) else [spec]:
        if isinstance(p, dict) and p.get("type") in ("noise", "multisine") and "f_max" in p:
            return (float(p.get("f_min", 0.1)), float(p["f_max"]))
    return None


def _bounds(b: dict) -> dict:
    out = {}
    for k, v in (b or {}).items():
        if k not in tuning.DEFAULT_BOUNDS:
            raise TuneError(f"tmd_tune.bounds.{k}: unknown; allowed are {sorted(tuning.DEFAULT_BOUNDS)}")
        if not (isinstance(v, (list, tuple)) and len(v) in (2, 3)):
            raise TuneError(f"tmd_tune.bounds.{k} = {v!r}: expected [lo, hi] or [lo, hi, log|lin]")
        out[k] = (float(v[0]), float(v[1]), v[2] if len(v) == 3 else tuning.DEFAULT_BOUNDS[k][2])
    return out


def write_tuned(path, plant, dp: DesignParams, design, ctl: ControlParams, row, result) -> None:
    """A controller parameter file in config/controller.yaml's layout."""
    d = {"r1": dp.r1, "r2": dp.r2, "c1a": dp.c1a, "c4a": design.derived.c4a, "k1a": design.derived.k1a,
         "beta1a": dp.beta1a, "use_recommended": False}
    c = {"rate_hz": ctl.rate_hz, "delay_steps": ctl.delay_steps, "force_limit": ctl.force_limit, "law": "ida_pbc"}
    head = (f"# Tuned by tmd-tune (seed {result['seed']}, scenario {result['scenario']}, box {result['box']}).\n"
            f"# Nonlinear cost: z1 RMS against the passive TMD, {row['z1_db_p95']:+.2f} dB (95th percentile over "
            f"{result['realisations']} realisations x {result['draws']} plant draws), worst {row['z1_db_worst']:+.2f} dB.\n"
            f"# See report.md beside this file. `tmd-design {os.path.basename(path)}` prints every check.\n")
    body = {"tmd_controller": {"ros__parameters": {"plant": {k: float(v) for k, v in asdict(plant).items()},
                                                   "design": {k: float(v) if not isinstance(v, bool) else v
                                                              for k, v in d.items()},
                                                   "control": c}}}
    with open(path, "w", encoding="utf-8") as f:
        f.write(head)
        yaml.safe_dump(body, f, sort_keys=False, default_flow_style=None)


def write_scenario(path, doc: dict, tuned_path: str) -> None:
    """The input scenario with the controller's plant and design from tuned.yaml: `tmd-run path` runs it."""
    with open(tuned_path, encoding="utf-8") as f:
        tuned = yaml.safe_load(f)["tmd_controller"]["ros__parameters"]
    out = {k: v for k, v in doc.items() if k != "tmd_tune"}
    ctl = dict(out["tmd_controller"])
    params = dict(ctl["ros__parameters"])
    params["plant"], params["design"] = tuned["plant"], tuned["design"]
    ctl["ros__parameters"] = params
    out["tmd_controller"] = ctl
    with open(path, "w", encoding="utf-8") as f:
        f.write("# The tuned scenario: the input scenario with tuned.yaml's plant and design (tmd-run this file).\n")
        yaml.safe_dump(out, f, sort_keys=False, default_flow_style=None)


def plot_front(path, st, fin, ref_st, best, n_fin) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    f = st.feasible
    ax.scatter(st.floor_db[f], st.force_db[f], s=6, c="0.75", label="feasible candidates (linear cost)")
    ax.plot(st.floor_db[st.front], st.force_db[st.front], "-o", ms=3, c="C0", label="Pareto front")
    ax.scatter(st.floor_db[fin], st.force_db[fin], s=60, facecolors="none", edgecolors="C1", linewidths=1.5,
               zorder=4, label="finalists (nonlinear stage)")
    for j, (name, m) in enumerate((("shipped default", "s"), ("paper design", "^"))):
        if np.isfinite(ref_st.floor_db[j]):
            ax.scatter(ref_st.floor_db[j], ref_st.force_db[j], marker=m, s=70, c="C3" if j == 0 else "C4", label=name)
        elif j == 1:
            ax.plot([], [], "^", c="C4", label="paper design: infeasible at this rate/delay")
    bx = np.concatenate([st.floor_db[fin], ref_st.floor_db])[best]
    by = np.concatenate([st.force_db[fin], ref_st.force_db])[best]
    ax.scatter([bx], [by], marker="*", s=220, c="C2", label="chosen", zorder=5)
    ax.set_xlabel("floor → z1 attenuation [dB] (vs passive TMD)")
    ax.set_ylabel("force → z1 attenuation [dB] (vs passive TMD)")
    ax.set_title("tmd-tune: floor against force attenuation (sampled-data linear cost)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(path, result, rows, best, n_fin) -> None:
    def fmt(v, spec="+.2f"):
        return "—" if v is None else format(v, spec)
    pick = [best] + [j for j in range(n_fin, len(rows)) if j != best]
    L = ["# tmd-tune report", "",
         f"Scenario: {result['scenario']}; seed {result['seed']}; {result['rate_hz']:g} Hz, delay "
         f"{result['delay_steps']} sample(s) (+{result['settings']['delay_margin']} margin required); "
         f"uncertainty box: {result['box']}.", "",
         f"Stage 1 (linear): {result['candidates']} candidates, {result['feasible']} feasible, Pareto front of "
         f"{result['front']} ({result['time_linear_s']} s). Stage 2 (nonlinear, batched rig simulator on Dask, "
         f"{result['workers']} worker(s)): {n_fin} finalists + default + paper, {result['realisations']} disturbance "
         f"realisations × {result['draws']} plant draws (nominal first), {result['steps']} steps each, "
         f"{result['lanes']} lanes ({result['time_nonlinear_s']} s). Ranked by the "
         f"{'95th percentile' if result['settings']['rank'] == 'p95' else 'worst'} of the z1 RMS against the passive "
         f"TMD on the same realisation and plant (dB, lower is better).", "",
         f"**Chosen: {result['chosen']}** → tuned.yaml", "",
         "![Pareto front](front.png)", "",
         "| design | r1 | r2 | c1a | c4a | k1a | z1 p95 [dB] | z1 worst [dB] | z1 scenario [dB] | F rms max [N] "
         "| F peak max [N] | stroke max [m] | linear floor [dB] | linear force [dB] | ρ at d | max delay | ρ box | feasible |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for j in pick:
        r = rows[j]
        d = r["design"]
        L.append(f"| {r['name']}{' (chosen)' if j == best else ''} | {d['r1']:.4g} | {d['r2']:.4g} | {d['c1a']:.4g} | "
                 f"{d['c4a']:.4g} | {d['k1a']:.4g} | {fmt(r['z1_db_p95'])} | {fmt(r['z1_db_worst'])} | "
                 f"{fmt(r['z1_db_scenario'])} | {fmt(r['force_rms_worst'], '.3g')} | {fmt(r['force_peak_worst'], '.3g')} | "
                 f"{fmt(r['stroke_worst'], '.3g')} | {fmt(r['linear_floor_db'])} | {fmt(r['linear_force_db'])} | "
                 f"{fmt(r['radius'], '.6f')} | {r['max_stable_delay']} | {fmt(r['radius_box'], '.6f')} | "
                 f"{'yes' if r['feasible'] else 'no'} |")
    L += ["", "All finalists:", "", "| design | z1 p95 [dB] | z1 worst [dB] | feasible |", "|---|---|---|---|"]
    for r in rows[:n_fin]:
        L.append(f"| {r['name']} | {fmt(r['z1_db_p95'])} | {fmt(r['z1_db_worst'])} | {'yes' if r['feasible'] else 'no'} |")
    L += ["", "ρ at d: spectral radius of the nominal sampled loop at the scenario's rate and delay; max delay: "
          "largest stable delay there; ρ box: worst radius over the vertices of the uncertainty box (stable < 1). "
          "Linear costs: sampled FRF of force and floor displacement to z1 integrated over flat spectra on "
          f"{result['settings']['force_band']} Hz (force) and the floor noise band, against the passive TMD.", ""]
    with open(path, "w", encoding="utf-8") as f:
        f.write("\n".join(L))


def main(argv: list[str] | None = None) -> int:
    ap = cli.parser("tmd-tune", __doc__, {0: "tuned", 1: "unusable input or the search failed", 130: "Ctrl-C"})
    ap.add_argument("scenario", nargs="?", help="tmd-run scenario file (default: tmd-run's embedded scenario)")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--uncertainty", type=float, metavar="P", help="± P %% box on m1, m2, k1, k2, c1, c2 (default 20)")
    g.add_argument("--plant-from", metavar="IDENT.json", help="tmd-identify result: estimates and 95 %% intervals")
    ap.add_argument("--budget", type=int, metavar="N", help="linear-stage candidates (default 8000)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the search, the draws and the realisations")
    ap.add_argument("--scheduler", metavar="ADDRESS", help="existing Dask scheduler, e.g. tcp://HOST:8786")
    ap.add_argument("--out", default="tune_out", help="output folder (default tune_out)")
    a = ap.parse_args(argv)
    if a.budget is not None and a.budget < 1:
        print(f"tmd-tune: --budget {a.budget}: must be >= 1", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    try:
        res = tune(a.scenario, uncertainty=a.uncertainty, plant_from=a.plant_from, budget=a.budget, seed=a.seed,
                   scheduler=a.scheduler, out=a.out)
    except (TuneError, ParameterError) as e:
        print(f"tmd-tune: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\ntmd-tune: interrupted", file=sys.stderr)
        return 130
    ch = next(r for r in res["designs"] if r["name"] == res["chosen"])
    de = next(r for r in res["designs"] if r["name"] == "default")
    print(f"tmd-tune: chosen {res['chosen']}: z1 {ch['z1_db_p95']:+.2f} dB (p95) vs shipped default "
          f"{de['z1_db_p95']:+.2f} dB; {time.monotonic() - t0:.0f} s")
    print(f"tmd-tune: wrote {os.path.join(a.out, 'tuned.yaml')} and {os.path.join(a.out, 'report.md')}; "
          f"run it: tmd-run {os.path.join(a.out, 'scenario.yaml')} --compare-passive")
    return 0


if __name__ == "__main__":
    sys.exit(main())
