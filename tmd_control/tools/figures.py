"""tmd-figures: reproduce the paper's Figures 2, 3, 6 and 7 from the model, with notes.

    tmd-figures [OUTDIR]

Writes PNGs and ``paper_notes.md`` into OUTDIR: the measured crossing of |Gz| over
|Gz0|, the plateau level, the neighbouring cases the text's numbers fit, and the
printed closed-form coefficients that disagree with the state-space model.
"""
from __future__ import annotations

import dataclasses
import os
import sys

import numpy as np

from tmd_control.core import frequency as fr
from tmd_control.core.design import Design, make_design
from tmd_control.core.params import PAPER_PLANT, config_from_dict
from tmd_control.tools import cli

PAPER_DESIGN = dict(r1=1.0, r2=1e-4, c1a=500.0)  #: Section 4.4, with (26) and (29)


def paper_design(k2: float, rate_hz: float = 10000.0, **design) -> Design:
    """The paper's case study with k2 (3: Figure 6, 50: Figure 7), design overrides allowed."""
    return make_design(config_from_dict({
        "plant": {**dataclasses.asdict(PAPER_PLANT), "k2": k2},
        "design": {**PAPER_DESIGN, **design},
        "control": {"rate_hz": rate_hz, "delay_steps": 1}}))


def gz_crossing(design: Design, omega: np.ndarray) -> tuple[float | None, float | None, float | None]:
    """(ω where |Gz| first rises above |Gz0| beyond 1 rad/s, |Gz| there [dB], max |Gz| above it [dB]).

    The plateau is taken up to the fastest continuous pole.
    """
    _, Gz0 = fr.open_loop(design.plant, omega)
    _, Gz = fr.closed_loop(design, omega)
    diff = fr.db(Gz) - fr.db(Gz0)
    for i in range(1, len(omega)):
        if omega[i] > 1.0 and diff[i - 1] <= 0 < diff[i]:
            # linear interpolation in log ω of the sign change
            f = diff[i - 1] / (diff[i - 1] - diff[i])
            w = float(np.exp(np.log(omega[i - 1]) + f * (np.log(omega[i]) - np.log(omega[i - 1]))))
            level = float(np.interp(np.log(w), np.log(omega), fr.db(Gz)))
            fast = max(abs(z.real) for z in design.poles)
            band = (omega >= w) & (omega <= fast)
            return w, level, float(np.max(fr.db(Gz)[band])) if band.any() else None
    return None, None, None


def printed_closed_loop_tf(d: Design) -> tuple[np.ndarray, np.ndarray]:
    """The paper's printed Section 4.4 GF numerator and denominator, as printed (for the notes)."""
    p, x = d.plant, d.derived
    r = x.r1 / x.r2
    num = np.array([p.m2, p.c2, x.k2a])
    den = np.array([p.m1 * p.m2, p.m2 * x.c1a + p.m1 * p.c2 + (2 + r) * p.m2 * p.c2,
                    x.c1a * p.c2 + (p.m1 + p.m2) * p.k1 + r * p.m2 * p.k2,
                    p.k2 * x.c1a + p.k1 * p.c2, p.k1 * p.k2])
    return num, den


def _single_mass_figures(outdir: str) -> list[str]:
    """Figures 2 and 3: the single-mass trade-off of Section 2 (m1 = 1)."""
    from tmd_control.tools.plots import bode_curves

    written = []
    w2 = fr.log_grid(1e-2, 1e2, 600)
    for fig, cases, which, title in (
            ("fig2_single_mass_force.png", [(1, 1), (10, 1), (1, 10)], 0,
             "Figure 2: single mass, force F → z1, $G_{s1}$"),
            ("fig3_single_mass_floor.png", [(1, 1), (0.1, 1), (1, 0.1)], 1,
             "Figure 3: single mass, floor z0 → z1, $G_{s2}$")):
        curves = []
        for wn, zeta in cases:
            numF, numz, den = fr.single_mass_tf(wn, zeta)
            g = fr.tf_response(numF if which == 0 else numz, den, w2)
            curves.append((f"ωn = {wn:g}, ζ = {zeta:g}", g, {}))
        path = os.path.join(outdir, fig)
        bode_curves(curves, w2, path, title, ylim=(-80, 40))
        written.append(path)
    return written


def _paper_case_figures(outdir: str, omega: np.ndarray) -> tuple[list[str], list[str]]:
    """Figures 6 and 7 (k2 = 3 and 50) with two neighbouring designs; returns (files, note lines)."""
    from tmd_control.tools.plots import bode_curves

    written = []
    notes = ["# The paper's figures, reproduced from the model", "",
             "Plant m1 = 10, m2 = 0.2, k1 = 10, c1 = 10, c2 = 2; design r1 = 1, r2 = 1e-4, c1a = 500, "
             "c4a = -c2 r1 (26), k1a = k1/r1 (29) (paper Section 4.4). All curves come from the "
             "state-space model (tmd_control.frequency).", ""]
    for k2, fig in ((3.0, "fig6_paper_k2_3.png"), (50.0, "fig7_paper_k2_50.png")):
        d = paper_design(k2)
        GF0, Gz0 = fr.open_loop(d.plant, omega)
        GF, Gz = fr.closed_loop(d, omega)
        n50 = paper_design(k2, c1a=50.0)
        n5 = paper_design(k2, r2=1e-5, rate_hz=1e5)
        _, Gz50 = fr.closed_loop(n50, omega)
        _, Gz5 = fr.closed_loop(n5, omega)
        curves = [("$G_{F0}$ open loop", GF0, {"color": "tab:blue", "ls": ":"}),
                  ("$G_{z0}$ open loop", Gz0, {"color": "tab:red", "ls": ":"}),
                  ("$G_F$ closed loop", GF, {"color": "tab:blue", "lw": 2}),
                  ("$G_z$ closed loop", Gz, {"color": "tab:red", "lw": 2}),
                  ("$G_z$ with c1a = 50 (neighbour)", Gz50, {"color": "tab:orange", "lw": 1}),
                  ("$G_z$ with r2 = 1e-5 (neighbour)", Gz5, {"color": "tab:purple", "lw": 1})]
        path = os.path.join(outdir, fig)
        bode_curves(curves, omega, path, f"Figure {6 if k2 == 3 else 7}: paper case, k2 = {k2:g}",
                    ylim=(-120, 25))
        written.append(path)
        notes.append(f"## k2 = {k2:g} ({fig})")
        notes.append("")
        poles = ", ".join(f"{z.real:.4g}" + (f"{z.imag:+.4g}j" if z.imag else "") for z in d.poles)
        notes.append(f"- closed-loop poles [rad/s]: {poles}; c3a = {d.derived.c3a:.6g}")
        for label, case in (("printed case c1a = 500, r2 = 1e-4", d), ("c1a = 50", n50), ("r2 = 1e-5", n5)):
            w, level, plateau = gz_crossing(case, omega)
            if w is None:
                notes.append(f"- {label}: |Gz| never rises above |Gz0| beyond 1 rad/s")
            else:
                notes.append(f"- {label}: |Gz| rises above |Gz0| at {w:.0f} rad/s ({level:.1f} dB there), "
                             f"highest |Gz| above that, up to the fast pole: {plateau:.1f} dB")
        notes.append("")
    return written, notes


def _departures() -> list[str]:
    """Note lines on where the model departs from the paper's text, with the numbers."""
    d = paper_design(3.0)
    num_p, den_p = printed_closed_loop_tf(d)
    num, _, den = fr.closed_loop_tf(d.plant, d.derived)
    GF_ss, _ = fr.closed_loop(d, np.array([1e-6]))
    return [
        "## Where the model departs from the text", "",
        "- The text says |Gz| > |Gz0| only above about 400 rad/s and stays under -50 dB there. "
        "With the printed numbers the model crosses much lower and sits on a plateau near -32 dB up to "
        "the fast pole: the desired floor damper c1a = 500 passes floor velocity through. The text's "
        "numbers are what the model gives for c1a = 50 or r2 = 1e-5 (both drawn as neighbours).",
        f"- Printed a2 = c1a c2 + (m1 + m2) k1 + (r1/r2) m2 k2 = {den_p[2]:.6g}; the model gives "
        f"a2 = c1a c2 + r1 k1a m2 + k2 m1 + (r1/r2) k2 m2 = {den[2]:.6g} (the printed one has k1 where "
        "k2 multiplies m1).",
        f"- Printed GF numerator m2 s² + c2 s + k2a: with k2a = k2/r2 = {d.derived.k2a:g} it gives "
        f"GF(0) = {num_p[-1] / den_p[-1]:.6g}; the state-space gives GF(0) = {GF_ss[0].real:.6g} = 1/k1, "
        f"which the numerator m2 s² + c2 s + k2 reproduces ({num[-1] / den[-1]:.6g}).",
        "- a3, a1, a0 and Gz's numerator (m2 s² + c2 s + k2)(c1a s + k1) agree with the model.",
        "- The paper's case is continuous-time. Its fast pole (about -2,059 rad/s) makes the sampled "
        "loop with ZOH unstable at 1 kHz and 2 kHz with one sample of delay; "
        "`tmd-design config/paper_k2_3.yaml --rate 1000` says so.", ""]


def write_figures(outdir: str) -> list[str]:
    """Figures 2, 3, 6, 7 and paper_notes.md into ``outdir``; returns the files written."""
    os.makedirs(outdir, exist_ok=True)
    omega = fr.log_grid(1e-3, 1e4, 1200)
    written = _single_mass_figures(outdir)
    files, notes = _paper_case_figures(outdir, omega)
    written += files
    notes += _departures()
    path = os.path.join(outdir, "paper_notes.md")
    with open(path, "w", encoding="utf-8") as f:
        f.write("\n".join(notes))
    written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    ap = cli.parser("tmd-figures", __doc__, {0: "figures written", 1: "OUTDIR cannot be written"})
    ap.add_argument("outdir", nargs="?", default="out/figures", help="output folder (default out/figures)")
    args = ap.parse_args(argv)
    try:
        for p in write_figures(args.outdir):
            print(p)
    except OSError as e:
        print(f"tmd-figures: cannot write to {args.outdir!r}: {e.strerror}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
