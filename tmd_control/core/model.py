"""Linear state-space model of the plant (spec Section 1), for analysis (no ROS imports).

State x = (x1, x2, p1, p2): relative displacements and absolute momenta (10).
Inputs: the actuator force plus the disturbance force (u + F) and the floor velocity
v0 = dz0/dt. Outputs: the measurements (x1, x2, dx1/dt, dx2/dt) the controller sees and
the absolute main-mass displacement y = z1 = x1 + z0 (11).

The cubic spring terms vanish in the linearisation about the origin, so these matrices
describe the linear plant exactly and the cubic plant near rest.
"""
from __future__ import annotations

import numpy as np

from tmd_control.core.params import ControlParams, PlantParams


def plant_matrices(plant: PlantParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (A, b, d) of dx/dt = A x + b (u + F) + d v0 (linearised (11))."""
    m1, m2, k1, k2, c1, c2 = plant.m1, plant.m2, plant.k1, plant.k2, plant.c1, plant.c2
    A = np.array([
        [0.0, 0.0, 1.0 / m1, 0.0],
        [0.0, 0.0, 0.0, 1.0 / m2],
        [-(k1 + k2), k2, -(c1 + c2) / m1, c2 / m2],
        [k2, -k2, c2 / m1, -c2 / m2],
    ])
    b = np.array([0.0, 0.0, 1.0, 0.0])
    d = np.array([-1.0, -1.0, c1, 0.0])
    return A, b, d


def measurement_matrices(plant: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """Return (Cm, Dm) with (x1, x2, dx1/dt, dx2/dt) = Cm x + Dm v0 (dx_i/dt = p_i/m_i - v0)."""
    Cm = np.diag([1.0, 1.0, 1.0 / plant.m1, 1.0 / plant.m2])
    Dm = np.array([0.0, 0.0, -1.0, -1.0])
    return Cm, Dm


def law_state_gain(plant: PlantParams, control: ControlParams, gains_row: np.ndarray | None
                   ) -> tuple[np.ndarray, float]:
    """Linear part of the selected law as u = Kx x + Kv v0.

    ``gains_row`` is the IDA-PBC gain on (x1, x2, dx1/dt, dx2/dt)
    (:meth:`tmd_control.law.Gains.measurement_row`); the baselines need none.
    """
    Cm, Dm = measurement_matrices(plant)
    if control.law in ("passive", "excitation"):  # no feedback (the excitation is an input, not a gain)
        return np.zeros(4), 0.0
    if control.law == "pd":  # u = -kp x1 - kd dx1/dt
        row = np.array([-control.kp, 0.0, -control.kd, 0.0])
    elif control.law == "skyhook":  # u = -c_sky dz1/dt = -c_sky p1/m1 (absolute velocity)
        return np.array([0.0, 0.0, -control.c_sky / plant.m1, 0.0]), 0.0
    else:
        if gains_row is None:
            raise ValueError("law 'ida_pbc' needs its gain row")
        row = np.asarray(gains_row, dtype=float)
    return row @ Cm, float(row @ Dm)


def closed_loop_matrices(plant: PlantParams, Kx: np.ndarray, Kv: float
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (A_cl, b, d_cl) of the continuous closed loop with u = Kx x + Kv v0."""
    A, b, d = plant_matrices(plant)
    return A + np.outer(b, Kx), b, d + b * Kv
