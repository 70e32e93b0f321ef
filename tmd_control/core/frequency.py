"""Frequency responses from the state-space model, continuous and sampled (no ROS imports).

GF0, Gz0: open loop (u = 0, passive TMD), F → z1 and z0 → z1.
GF, Gz: closed loop with the configured law, same pairs (paper Section 4.4).
The sampled-data versions hold u, F and the floor velocity over each period (ZOH), so
z0 is piecewise linear between samples; they are defined up to the Nyquist frequency.

The closed forms below were derived from the model (not copied from the paper, whose
printed a2 and GF numerator are wrong; see docs/paper-notes.md) and are tested against
the state-space at many frequencies.
"""
from __future__ import annotations

import numpy as np

from tmd_control.core import model
from tmd_control.core.design import Derived, Design
from tmd_control.core.params import PlantParams
from tmd_control.core.sampled import loop_matrix, zoh_discretise


def db(g: np.ndarray) -> np.ndarray:
    """Gain in decibels, 20 log10 |g|."""
    return 20.0 * np.log10(np.abs(g))


def ss_response(A: np.ndarray, b: np.ndarray, c: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """c (jω I - A)⁻¹ b for each ω (SISO, no feedthrough)."""
    n = A.shape[0]
    out = np.empty(len(omega), dtype=complex)
    eye = np.eye(n)
    for i, w in enumerate(omega):
        out[i] = c @ np.linalg.solve(1j * w * eye - A, b)
    return out


def continuous_responses(plant: PlantParams, Kx: np.ndarray, Kv: float, omega: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
    """(G_F, G_z) of the continuous loop u = Kx x + Kv v0; Kx = 0 gives the open loop."""
    A_cl, b, d_cl = model.closed_loop_matrices(plant, Kx, Kv)
    c = np.array([1.0, 0.0, 0.0, 0.0])  # y = x1 + z0
    s = 1j * np.asarray(omega, dtype=float)
    GF = ss_response(A_cl, b, c, omega)
    Gz = s * ss_response(A_cl, d_cl, c, omega) + 1.0  # z0 enters as v0 = s z0, plus y = x1 + z0
    return GF, Gz


def open_loop(plant: PlantParams, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(GF0, Gz0): the passive TMD, u = 0."""
    return continuous_responses(plant, np.zeros(4), 0.0, omega)


def closed_loop(design: Design, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(GF, Gz) of the continuous loop with the design's configured law."""
    Kx, Kv = design.kx()
    return continuous_responses(design.plant, Kx, Kv, omega)


def augmented_zoh(plant: PlantParams, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH discretisation of the plant augmented with z0 (state (x, z0), held inputs (u, F, v0)):
    (Ad 5×5, Bd 5×3); z0 integrates v0."""
    A, b, d = model.plant_matrices(plant)
    Aa = np.zeros((5, 5))
    Aa[:4, :4] = A
    Ba = np.zeros((5, 3))
    Ba[:4, 0] = b
    Ba[:4, 1] = b
    Ba[:4, 2] = d
    Ba[4, 2] = 1.0
    return zoh_discretise(Aa, Ba, 1.0 / rate_hz)


def sampled_responses(plant: PlantParams, Kx: np.ndarray, Kv: float, rate_hz: float,
                      delay_steps: int, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(G_F, G_z) of the sampled-data loop at z = e^{jωTs}; NaN above Nyquist."""
    Ts = 1.0 / rate_hz
    Ad, Bd = augmented_zoh(plant, rate_hz)
    Kxa = np.append(Kx, 0.0)
    Phi = loop_matrix(Ad, Bd[:, 0], Kxa, delay_steps)
    n = Phi.shape[0]
    # the law's feedthrough of v0 enters where the state gain enters: q1 (or u directly, d = 0)
    BF = np.zeros(n)
    BF[:5] = Bd[:, 1]
    Bv = np.zeros(n)
    Bv[:5] = Bd[:, 2]
    if delay_steps == 0:
        Bv[:5] += Bd[:, 0] * Kv
    else:
        Bv[5] += Kv
    c = np.zeros(n)
    c[0] = 1.0
    c[4] = 1.0  # y = x1 + z0
    GF = np.full(len(omega), np.nan, dtype=complex)
    Gz = np.full(len(omega), np.nan, dtype=complex)
    eye = np.eye(n)
    for i, w in enumerate(omega):
        if w >= np.pi * rate_hz:
            continue
        z = np.exp(1j * w * Ts)
        GF[i] = c @ np.linalg.solve(z * eye - Phi, BF)
        Gz[i] = (c @ np.linalg.solve(z * eye - Phi, Bv)) * (z - 1.0) / Ts  # v0 = (z - 1)/Ts z0
    return GF, Gz


def sampled_loop(design: Design, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(GF, Gz) of the design's sampled-data loop at its rate and delay."""
    Kx, Kv = design.kx()
    return sampled_responses(design.plant, Kx, Kv, design.control.rate_hz,
                             design.control.delay_steps, omega)


# --- closed forms (highest power first), derived from the model -------------------------

def open_loop_tf(plant: PlantParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(numF, numz, den) of GF0 = numF/den, Gz0 = numz/den; numz = (c1 s + k1) numF."""
    m1, m2, k1, k2, c1, c2 = plant.m1, plant.m2, plant.k1, plant.k2, plant.c1, plant.c2
    numF = np.array([m2, c2, k2])
    den = np.array([m1 * m2, c1 * m2 + c2 * (m1 + m2), c1 * c2 + k1 * m2 + k2 * (m1 + m2),
                    c2 * k1 + c1 * k2, k1 * k2])
    return numF, np.polymul([c1, k1], numF), den


def closed_loop_tf(plant: PlantParams, d: Derived) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(numF, numz, den) of the IDA-PBC closed loop for any free parameters.

    den = m1 m2 s⁴ + a3 s³ + a2 s² + a1 s + a0 with
    a3 = m2 c1a + m1 c2 + 2 m2 c2 - m2 (c2 r1 + 2 c4a)/r2,
    a2 = c1a c2 + r1 k1a m2 + k2 m1 + (r1/r2) k2 m2,
    a1 = c1a k2 + r1 k1a c2,  a0 = r1 k1a k2;
    numF = m2 s² + c2 s + k2,  numz = (c1a s + r1 k1a) numF.
    """
    m1, m2, k2, c2 = plant.m1, plant.m2, plant.k2, plant.c2
    r1, r2, c1a, c4a, k1a = d.r1, d.r2, d.c1a, d.c4a, d.k1a
    numF = np.array([m2, c2, k2])
    den = np.array([m1 * m2,
                    m2 * c1a + m1 * c2 + 2 * m2 * c2 - m2 * (c2 * r1 + 2 * c4a) / r2,
                    c1a * c2 + r1 * k1a * m2 + k2 * m1 + (r1 / r2) * k2 * m2,
                    c1a * k2 + r1 * k1a * c2,
                    r1 * k1a * k2])
    return numF, np.polymul([c1a, r1 * k1a], numF), den


def single_mass_tf(omega_n: float, zeta: float, m1: float = 1.0
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Section 2, system (1): (numF, numz, den) with den = s² + 2ζωn s + ωn²,

    Gs1 = numF/den = 1/(m1 den) (F → z1) and Gs2 = numz/den = (2ζωn s + ωn²)/den (z0 → z1).
    """
    den = np.array([1.0, 2 * zeta * omega_n, omega_n ** 2])
    return np.array([1.0 / m1]), np.array([2 * zeta * omega_n, omega_n ** 2]), den


def tf_response(num: np.ndarray, den: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """num(jω)/den(jω)."""
    s = 1j * np.asarray(omega, dtype=float)
    return np.polyval(num, s) / np.polyval(den, s)


def log_grid(omega_min: float = 1e-3, omega_max: float = 1e4, points: int = 600) -> np.ndarray:
    """Logarithmic angular-frequency grid [rad/s]."""
    return np.logspace(np.log10(omega_min), np.log10(omega_max), points)
