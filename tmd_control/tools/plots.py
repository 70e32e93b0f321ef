"""Bode-magnitude plots of the designs and of the paper's figures (matplotlib, Agg)."""
from __future__ import annotations

import numpy as np

from tmd_control.core import frequency as fr
from tmd_control.core.design import Design


def _figure(title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5), dpi=120)
    ax.set_title(title)
    ax.set_xscale("log")
    ax.set_xlabel("Angular frequency ω [rad/s]")
    ax.set_ylabel("Gain [dB]")
    ax.grid(True, which="both", alpha=0.3)
    return fig, ax


def _save(fig, path: str) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def bode_design(design: Design, omega: np.ndarray, path: str, title: str | None = None,
                sampled: bool = True) -> None:
    """GF0, Gz0 (open loop), GF, Gz (closed loop) and, dashed, the sampled-data loop."""
    GF0, Gz0 = fr.open_loop(design.plant, omega)
    GF, Gz = fr.closed_loop(design, omega)
    p = design.params
    fig, ax = _figure(title or f"{design.control.law}: r1={p.r1:g}, r2={p.r2:g}, c1a={p.c1a:g}, "
                               f"k2={design.plant.k2:g}")
    ax.plot(omega, fr.db(GF0), color="tab:blue", lw=1.2, ls=":", label="$G_{F0}$ open loop (F→z1)")
    ax.plot(omega, fr.db(Gz0), color="tab:red", lw=1.2, ls=":", label="$G_{z0}$ open loop (z0→z1)")
    ax.plot(omega, fr.db(GF), color="tab:blue", lw=1.8, label="$G_F$ closed loop, continuous")
    ax.plot(omega, fr.db(Gz), color="tab:red", lw=1.8, label="$G_z$ closed loop, continuous")
    if sampled and design.sampled is not None:
        sF, sz = fr.sampled_loop(design, omega)
        tag = f"{design.control.rate_hz:g} Hz, {design.control.delay_steps} delay"
        if design.sampled.stable:
            ax.plot(omega, fr.db(sF), color="navy", lw=1.0, ls="--", label=f"$G_F$ sampled ({tag})")
            ax.plot(omega, fr.db(sz), color="darkred", lw=1.0, ls="--", label=f"$G_z$ sampled ({tag})")
        else:
            ax.text(0.02, 0.03, f"sampled loop UNSTABLE at {tag} (ρ = {design.sampled.spectral_radius:.4f})",
                    transform=ax.transAxes, color="darkred")
        nyq = np.pi * design.control.rate_hz
        if omega[0] < nyq < omega[-1]:
            ax.axvline(nyq, color="gray", lw=0.8, ls="-.", label="Nyquist π fs")
    ax.set_ylim(-160, 30)
    ax.legend(loc="lower left", fontsize=8)
    _save(fig, path)


def bode_curves(curves: list[tuple[str, np.ndarray, dict]], omega: np.ndarray, path: str,
                title: str, ylim=(-100, 25)) -> None:
    """Several gain curves (label, complex response, line style kwargs) on one axis."""
    fig, ax = _figure(title)
    for label, g, style in curves:
        ax.plot(omega, fr.db(g), label=label, **style)
    ax.set_ylim(*ylim)
    ax.legend(loc="lower left", fontsize=8)
    _save(fig, path)
