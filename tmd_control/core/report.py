"""The design report: the ``tmd-design --json`` object, the text summary, and loading a design from a parameter file."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from tmd_control.core import frequency as fr
from tmd_control.core.design import Design, make_design
from tmd_control.core.params import config_from_dict, load_yaml


def _finite_or_none(values) -> list:
    return [float(v) if math.isfinite(v) else None for v in values]


def design_json(design: Design, omega: np.ndarray) -> dict:
    """The full ``--json`` object: the design plus its frequency response."""
    GF0, Gz0 = fr.open_loop(design.plant, omega)
    out = design.as_dict()
    if design.poles:
        GF, Gz = fr.closed_loop(design, omega)
        resp = {"GF_db": _finite_or_none(fr.db(GF)), "Gz_db": _finite_or_none(fr.db(Gz))}
        if design.sampled is not None and design.sampled.stable:
            sF, sz = fr.sampled_loop(design, omega)
            resp["GF_sampled_db"] = _finite_or_none(fr.db(sF))
            resp["Gz_sampled_db"] = _finite_or_none(fr.db(sz))
    else:
        resp = {"GF_db": None, "Gz_db": None}
    out["frequency_response"] = {"omega": omega.tolist(), **resp,
                                 "GF0_db": _finite_or_none(fr.db(GF0)),
                                 "Gz0_db": _finite_or_none(fr.db(Gz0))}
    return out


def text_report(design: Design) -> str:
    """A human-readable summary: derived system, gains, checks, poles, sampled loop."""
    d, g = design.derived, design.gains
    lines = [f"IDA-PBC design for plant {dataclasses.asdict(design.plant)}",
             f"  free: r1={d.r1:g} r2={d.r2:g} c1a={d.c1a:g} c4a={d.c4a:g} k1a={d.k1a:g} "
             f"beta1a={d.beta1a:g} (use_recommended={design.params.use_recommended})",
             "  derived desired system (18), (22), (32):"]
    for k in ("m1a", "m2a", "k2a", "beta2a", "c2a", "c3a", "jf"):
        lines.append(f"    {k:7s} = {getattr(d, k):.10g}")
    lines.append("  gains of u = beta_delta δ³ + beta_x1 x1³ + k_delta δ + k_x1 x1 + c_delta δ̇ + c_x1 ẋ1:")
    for k, v in g.as_dict().items():
        lines.append(f"    {k:10s} = {v:.10g}")
    lines.append("  checks:")
    for c in design.checks:
        lines.append(f"    [{'ok' if c.ok else 'FAIL':4s}] {c.name}: {c.detail}")
    if design.poles:
        lines.append("  continuous closed-loop poles [rad/s]: "
                     + ", ".join(f"{z.real:.6g}{z.imag:+.6g}j" if z.imag else f"{z.real:.6g}"
                                 for z in design.poles))
    if design.sampled:
        s = design.sampled
        lines.append(f"  sampled loop: {s.rate_hz:g} Hz, delay {s.delay_steps}: spectral radius "
                     f"{s.spectral_radius:.9f} ({'stable' if s.stable else 'UNSTABLE'}), "
                     f"largest stable delay {s.max_stable_delay_steps}")
    for n in design.notes:
        lines.append(f"  note: {n}")
    lines.append(f"  design is {'VALID' if design.valid else 'INVALID'}")
    return "\n".join(lines)


def load_design(path: str, rate: float | None = None, delay: int | None = None) -> Design:
    """Read a controller parameter file, apply overrides, derive and validate."""
    params = load_yaml(path)
    control = dict(params.get("control", {}) or {})
    if rate is not None:
        control["rate_hz"] = rate
    if delay is not None:
        control["delay_steps"] = delay
    params = {**params, "control": control}
    return make_design(config_from_dict(params))
