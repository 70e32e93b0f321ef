"""The simulated rig: plant + sensor model + actuator model, stepped once per period (no ROS).

The plant node drives a :class:`Rig`; :func:`run_lockstep` drives the same Rig offline
with the law, so a lockstep ROS run and the offline run give the same trajectory.

Per step k (t_k = k Ts):
  1. ``sample()``: the sensors' output for step k: the true relative (x1, x2, ẋ1, ẋ2),
     ``sensor.delay_steps`` samples old, plus seeded Gaussian noise, then quantised;
  2. ``advance(u_cmd)``: the actuator delays the command ``actuator.delay_steps``
     samples, passes it through a first-order lag, saturates it, and the plant
     integrates one period with that force held. ``advance(None)``: no new command
     arrived this period; the drive holds the last one until its command watchdog
     (``actuator.command_timeout`` of simulated time) drops the command to zero, as a
     real drive does when its controller dies. The watchdog clears when commands return.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from tmd_control.core.law import Law, saturate
from tmd_control.core.params import ParameterError, PlantParams

from tmd_plant_sim.disturbances import Profile
from tmd_plant_sim.plant import PlantIntegrator


def _value(section: str, data: Mapping[str, Any], key: str, default, *, minimum=0.0, integer=False):
    v = data.get(key, default)
    ok_type = isinstance(v, int) if integer else isinstance(v, (int, float))
    if isinstance(v, bool) or not ok_type or not math.isfinite(v) or v < minimum:
        kind = "a whole number" if integer else "a finite number"
        raise ParameterError(f"{section}.{key} = {v!r}: expected {kind} >= {minimum:g}")
    return int(v) if integer else float(v)


@dataclass(frozen=True)
class SensorModel:
    """Noise (standard deviation), quantisation step (0 = none) and delay of the sensors."""

    noise_position: float = 0.0  #: [m]
    noise_velocity: float = 0.0  #: [m/s]
    quantization_position: float = 0.0  #: [m]
    quantization_velocity: float = 0.0  #: [m/s]
    delay_steps: int = 0

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "SensorModel":
        return cls(*(_value("sensor", d, k, 0.0) for k in ("noise_position", "noise_velocity",
                                                            "quantization_position",
                                                            "quantization_velocity")),
                   _value("sensor", d, "delay_steps", 0, integer=True))


@dataclass(frozen=True)
class ActuatorModel:
    """Saturation, first-order lag time constant (0 = none), delay and command watchdog of the drive."""

    force_limit: float = math.inf  #: [N]
    time_constant: float = 0.0  #: [s]
    delay_steps: int = 0
    #: [s] no new command for this long: the drive's command drops to zero; 0 = no watchdog
    command_timeout: float = 0.05

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "ActuatorModel":
        limit = d.get("force_limit", math.inf)
        if limit is None or (isinstance(limit, float) and (math.isinf(limit) or limit <= 0)):
            limit = math.inf
        else:
            limit = _value("actuator", d, "force_limit", math.inf, minimum=1e-12)
        return cls(limit, _value("actuator", d, "time_constant", 0.0),
                   _value("actuator", d, "delay_steps", 0, integer=True),
                   _value("actuator", d, "command_timeout", 0.05))


def _quantise(v: float, q: float) -> float:
    return q * round(v / q) if q > 0 else v


class Rig:
    """Plant, sensors and actuator advanced in whole control periods."""

    def __init__(self, plant: PlantParams, rate_hz: float, floor: Profile | None = None,
                 force: Profile | None = None, sensor: SensorModel = SensorModel(),
                 actuator: ActuatorModel = ActuatorModel(), x0=(0.0, 0.0, 0.0, 0.0), seed: int = 0,
                 substeps: int | None = None, integrator: str = "rk4"):
        self.period = 1.0 / rate_hz
        self.sim = PlantIntegrator(plant, self.period, floor, force, x0, substeps, integrator)
        self.sensor, self.actuator = sensor, actuator
        self.rng = np.random.default_rng(seed)
        self.k = 0
        self._meas = deque(maxlen=sensor.delay_steps + 1)
        self._cmd = deque([0.0] * actuator.delay_steps, maxlen=actuator.delay_steps + 1)
        self.u_applied = 0.0
        self._held = 0.0  # the drive's last command [N]
        self._since = 0  # periods since the last new command
        self.watchdog_tripped = False  #: the command watchdog holds the command at zero
        self.watchdog_faults = 0  #: times the watchdog tripped
        tau = actuator.time_constant
        self._alpha = 1.0 - math.exp(-self.period / tau) if tau > 0 else 1.0

    @property
    def t(self) -> float:
        """Simulated time of step k [s]."""
        return self.k * self.period

    def sample(self) -> tuple[float, float, float, float, int]:
        """Sensor output at step k: (x1, x2, ẋ1, ẋ2, step index it was measured at)."""
        self.sim.t = self.t
        self._meas.append((self.k, *self.sim.measure()))
        k_m, x1, x2, v1, v2 = self._meas[0]
        s = self.sensor
        if s.noise_position > 0:
            x1, x2 = x1 + self.rng.normal(0, s.noise_position), x2 + self.rng.normal(0, s.noise_position)
        if s.noise_velocity > 0:
            v1, v2 = v1 + self.rng.normal(0, s.noise_velocity), v2 + self.rng.normal(0, s.noise_velocity)
        return (_quantise(x1, s.quantization_position), _quantise(x2, s.quantization_position),
                _quantise(v1, s.quantization_velocity), _quantise(v2, s.quantization_velocity), k_m)

    def truth(self) -> dict[str, float]:
        """Ground truth at step k: absolute z, ż of floor, main mass, TMD, and F."""
        self.sim.t = self.t
        z0, z1, z2, v0, v1, v2 = self.sim.absolute()
        return {"z0": z0, "z1": z1, "z2": z2, "v0": v0, "v1": v1, "v2": v2,
                "F": float(self.sim.force.value(self.t))}

    def _command(self, u_cmd: float | None) -> float:
        """The drive's command this period: the new one, the held one, or zero once the watchdog trips."""
        if u_cmd is not None:
            self._held, self._since = float(u_cmd), 0
            self.watchdog_tripped = False
            return self._held
        self._since += 1
        timeout = self.actuator.command_timeout
        if timeout > 0 and self._since * self.period >= timeout - 1e-12:
            if not self.watchdog_tripped:
                self.watchdog_tripped = True
                self.watchdog_faults += 1
            return 0.0
        return self._held

    def advance(self, u_cmd: float | None) -> float:
        """Apply the command through the actuator and integrate one period; returns the force applied.

        ``u_cmd`` None: no new command this period (the drive holds the last one, see ``_command``).
        """
        self._cmd.append(self._command(u_cmd))
        u = self._cmd.popleft() if self.actuator.delay_steps else self._cmd.pop()
        self.u_applied += self._alpha * (u - self.u_applied)
        self.u_applied, _ = saturate(self.u_applied, self.actuator.force_limit)
        self.sim.t = self.t
        self.sim.advance(self.u_applied)
        self.k += 1
        return self.u_applied


@dataclass
class RigRun:
    """An offline lockstep run, one row per step."""

    t: np.ndarray
    z1: np.ndarray
    x1: np.ndarray
    x2: np.ndarray
    u: np.ndarray  #: force computed by the law (after its saturation)
    u_applied: np.ndarray


def run_lockstep(rig: Rig, law: Law, steps: int, force_limit: float = math.inf) -> RigRun:
    """The loop the lockstep ROS run performs, offline: sample, law, saturate, advance."""
    t, z1, x1, x2, u, ua = (np.empty(steps) for _ in range(6))
    for i in range(steps):
        s = rig.sample()
        g = rig.truth()
        t[i], z1[i] = rig.t, g["z1"]
        x1[i], x2[i] = rig.sim.state[0], rig.sim.state[1]
        u[i], _ = saturate(law(s[0], s[1], s[2], s[3], math.nan), force_limit)
        ua[i] = rig.advance(u[i])
    return RigRun(t, z1, x1, x2, u, ua)
