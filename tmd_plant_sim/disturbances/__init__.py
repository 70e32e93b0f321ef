"""Disturbance profiles: floor displacement z0(t) and force F(t) (no ROS imports).

A profile is described by a small dict, as it comes from YAML, e.g. ``{type: chirp,
amplitude: 0.01, f0: 0.1, f1: 20, duration: 30}``; :func:`make_profile` builds it and
says what is wrong, :func:`make_floor` also refuses one that jumps (the plant needs z0
and ż0 consistently: its state uses the floor velocity). The signals are in
:mod:`.profiles`, recorded motion in :mod:`.records`.
"""
from __future__ import annotations

import math
from typing import Any, Callable, Mapping

import numpy as np

from tmd_control.core.params import ParameterError

from tmd_plant_sim.disturbances.profiles import (ISO_CLASSES, Chirp, Profile, Pulse, Step, Sum,  # noqa: F401
                                                 SumOfCosines, Zero, iso8608_gd0)
from tmd_plant_sim.disturbances.records import (G, Recorded, elcentro_path, integrate_accelerogram,  # noqa: F401
                                                read_at2, read_csv, record_profile)
from tmd_plant_sim.disturbances.spec import num as _num, window as _window


def _step(spec: Mapping[str, Any], t0: float, rng) -> Profile:
    return Step(_num(spec, "amplitude"), t0, _num(spec, "rise_time", 0.0, nonneg=True))


def _pulse(spec: Mapping[str, Any], t0: float, rng) -> Profile:
    shape = spec.get("shape", "half_sine")
    if shape not in ("rect", "half_sine"):
        raise ParameterError(f"disturbance 'pulse': shape = {shape!r}; expected rect or half_sine")
    return Pulse(_num(spec, "amplitude"), _num(spec, "width", positive=True), t0,
                 _num(spec, "period", 0.0, nonneg=True), int(_num(spec, "count", 1, positive=True)), shape)


def _impulse(spec: Mapping[str, Any], t0: float, rng) -> Profile:
    """A half-sine pulse of area J [N s]: amplitude J π / (2 width)."""
    w = _num(spec, "width", 0.01, positive=True)
    return Pulse(_num(spec, "impulse") * math.pi / (2 * w), w, t0)


def _sine(spec: Mapping[str, Any], t0: float, rng) -> Profile:
    return SumOfCosines([_num(spec, "amplitude")], [_num(spec, "frequency", positive=True)],
                        [math.radians(_num(spec, "phase_deg", 0.0)) - math.pi / 2], t0,
                        _num(spec, "fade_in", 0.0, nonneg=True))


def _chirp(spec: Mapping[str, Any], t0: float, rng) -> Profile:
    f0, f1 = _num(spec, "f0", positive=True), _num(spec, "f1", positive=True)
    return Chirp(_num(spec, "amplitude"), f0, f1, _num(spec, "duration", positive=True), t0)


def _multisine(spec: Mapping[str, Any], t0: float, rng) -> Profile:
    """Schroeder-phased cosines (low crest factor) whose sum has RMS ``amplitude``."""
    if "frequencies" in spec:
        freqs = np.asarray(spec["frequencies"], dtype=float)
    else:
        freqs = np.geomspace(_num(spec, "f_min", positive=True), _num(spec, "f_max", positive=True),
                             int(_num(spec, "count", 10, positive=True)))
    n = len(freqs)
    amp = _num(spec, "amplitude")  # RMS of the sum
    k = np.arange(1, n + 1)
    phases = -np.pi * k * (k - 1) / n  # Schroeder phases: low crest factor
    return SumOfCosines(np.full(n, amp * math.sqrt(2.0 / n)), freqs, phases, t0,
                        _num(spec, "fade_in", 1.0, nonneg=True), *_window(spec))


def _noise(spec: Mapping[str, Any], t0: float, rng) -> Profile:
    """Band-limited noise of RMS ``rms``: ``components`` cosines, jittered frequencies, random phases."""
    fmin, fmax = _num(spec, "f_min", 0.1, positive=True), _num(spec, "f_max", positive=True)
    n = int(_num(spec, "components", 400, positive=True))
    df = (fmax - fmin) / n
    freqs = fmin + df * (np.arange(n) + rng.uniform(0, 1, n))
    rms = _num(spec, "rms")
    return SumOfCosines(np.full(n, rms * math.sqrt(2.0 / n)), freqs, rng.uniform(0, 2 * np.pi, n),
                        t0, _num(spec, "fade_in", 1.0, nonneg=True), *_window(spec))


def _iso8608(spec: Mapping[str, Any], t0: float, rng) -> Profile:
    """A road of ISO 8608 class driven at ``speed``: h(x) = Σ √(2 Gd(n_i) Δn) cos(2π n_i x + φ_i)."""
    gd0 = iso8608_gd0(str(spec.get("road_class", "C")))
    v = _num(spec, "speed", positive=True)
    n_min, n_max = _num(spec, "n_min", 0.011, positive=True), _num(spec, "n_max", 2.83, positive=True)
    count = int(_num(spec, "components", 400, positive=True))
    n_edges = np.geomspace(n_min, n_max, count + 1)
    n_i = np.sqrt(n_edges[:-1] * n_edges[1:])
    dn = np.diff(n_edges)
    gd = gd0 * (n_i / 0.1) ** -2.0
    amps = np.sqrt(2.0 * gd * dn)
    return SumOfCosines(amps, n_i * v, rng.uniform(0, 2 * np.pi, count), t0,
                        _num(spec, "fade_in", 1.0, nonneg=True), *_window(spec))


BUILDERS: dict[str, Callable[[Mapping[str, Any], float, Any], Profile]] = {
    "none": lambda spec, t0, rng: Zero(), "step": _step, "pulse": _pulse, "impulse": _impulse,
    "sine": _sine, "chirp": _chirp, "multisine": _multisine, "noise": _noise, "iso8608": _iso8608,
    "record": lambda spec, t0, rng: record_profile(spec),
}
"""Each disturbance type's builder: (spec, t0, seeded generator) → profile."""


def make_profile(spec: Any) -> Profile:
    """Build a profile from its dict (or a list of dicts, summed); None means no disturbance."""
    if spec is None:
        return Zero()
    if isinstance(spec, (list, tuple)):
        return Sum([make_profile(s) for s in spec])
    if not isinstance(spec, Mapping) or "type" not in spec:
        raise ParameterError(f"disturbance: expected a mapping with a 'type', got {spec!r}")
    build = BUILDERS.get(spec["type"])
    if build is None:
        raise ParameterError(f"disturbance type {spec['type']!r} unknown; expected one of {', '.join(BUILDERS)}")
    rng = np.random.default_rng(int(spec.get("seed", 0)))
    return build(spec, _num(spec, "t0", 0.0), rng)


def make_floor(spec: Any) -> Profile:
    """A floor displacement profile; refuses one that jumps (the plant needs a finite ż0)."""
    p = make_profile(spec)
    jumps = p.jumps()
    if jumps:
        raise ParameterError(f"floor displacement {spec!r} jumps (the floor needs a finite velocity): "
                             + "; ".join(jumps))
    return p
