"""tmd-design and tmd-figures as a user runs them: exit codes, JSON, plots, notes."""
import json
import os
import subprocess
import sys

import pytest

from conftest import ROOT


def run(*args):
    return subprocess.run([sys.executable, "-m", "tmd_control.tools.design", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_paper_case_json_has_the_numbers():
    r = run("config/paper_k2_3.yaml", "--json", "--points", "50")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert set(out) >= {"plant", "design", "derived", "gains", "checks", "valid", "closed_loop_poles",
                        "sampled", "frequency_response"}
    assert out["valid"] is True
    assert out["derived"]["c3a"] == pytest.approx(20001.9998)  # c1a (r1-1) + c2 (r1²/r2 + r1 - r2)
    assert out["gains"] == pytest.approx(dict(beta_delta=0.0, beta_x1=0.0, k_delta=29997.0, k_x1=0.0,
                                              c_delta=20002.0, c_x1=-490.0))
    re_parts = sorted(p[0] for p in out["closed_loop_poles"])
    assert re_parts[0] == pytest.approx(-2059, rel=5e-3)
    assert set(out["sampled"]) >= {"rate_hz", "delay_steps", "spectral_radius", "stable",
                                   "max_stable_delay_steps"}
    assert out["sampled"]["rate_hz"] == 10000.0 and out["sampled"]["stable"] is True
    fr = out["frequency_response"]
    assert len(fr["omega"]) == 50 and {"GF_db", "Gz_db", "GF0_db", "Gz0_db"} <= set(fr)
    assert fr["GF_db"][0] == pytest.approx(-20.0, abs=0.1)  # 1/k1 at low frequency
    assert all(set(c) >= {"name", "ok", "value", "detail"} for c in out["checks"])


def test_invalid_design_exits_2_and_names_the_condition():
    r = run("config/paper_k2_3.yaml", "--rate", "1000")
    assert r.returncode == 2
    assert "FAILED sampled_stable" in r.stderr and "1.428" in r.stderr


def test_unusable_input_exits_1(tmp_path):
    assert "cannot read parameter file" in run(str(tmp_path / "missing.yaml")).stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("tmd_controller:\n  ros__parameters:\n    plant: {m1: -1, m2: 1, k1: 1, k2: 1, c1: 1, c2: 1}\n"
                   "    design: {r1: 1, r2: 0.01, c1a: 5}\n")
    r = run(str(bad))
    assert r.returncode == 1 and "plant.m1 = -1: must be > 0" in r.stderr
    assert "Traceback" not in r.stderr
    bad.write_text("tmd_controller:\n  ros__parameters:\n    plant: {m1: abc, m2: 1, k1: 1, k2: 1, c1: 1, c2: 1}\n"
                   "    design: {r1: 1, r2: 0.01, c1a: 5}\n")
    r = run(str(bad))
    assert r.returncode == 1 and "plant.m1 = 'abc'" in r.stderr
    bad.write_text("tmd_controller:\n  ros__parameters:\n    plant: {m1: .nan, m2: 1, k1: 1, k2: 1, c1: 1, c2: 1}\n"
                   "    design: {r1: 1, r2: 0.01, c1a: 5}\n")
    r = run(str(bad))
    assert r.returncode == 1 and "must be finite" in r.stderr
    bad.write_text("tmd_controller:\n  ros__parameters:\n    design: {r1: 1, r2: 0.01, c1a: 5}\n")
    r = run(str(bad))
    assert r.returncode == 1 and "missing section 'plant'" in r.stderr


def test_plot_is_written(tmp_path):
    out = tmp_path / "bode.png"
    r = run("config/controller.yaml", "--plot", str(out), "--points", "100")
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20000


def test_figures_reproduce_the_spec_numbers(tmp_path):
    r = subprocess.run([sys.executable, "-m", "tmd_control.tools.figures", str(tmp_path)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    for f in ("fig2_single_mass_force.png", "fig3_single_mass_floor.png", "fig6_paper_k2_3.png",
              "fig7_paper_k2_50.png"):
        assert os.path.getsize(tmp_path / f) > 20000
    notes = (tmp_path / "paper_notes.md").read_text()
    import re
    # docs/ida-pbc-spec.md §4: printed case crosses at about 41 rad/s near -32 dB; c1a = 50: about 414 rad/s,
    # -52 dB; r2 = 1e-5: about 404 rad/s, -52 dB
    k2_3 = notes.split("## k2 = 50")[0]
    found = re.findall(r"rises above \|Gz0\| at (\d+) rad/s \((-?[\d.]+) dB", k2_3)
    (w0, l0), (w1, l1), (w2, l2) = [(float(a), float(b)) for a, b in found]
    assert w0 == pytest.approx(41, rel=0.05) and l0 == pytest.approx(-32, abs=1)
    assert w1 == pytest.approx(414, rel=0.03) and l1 == pytest.approx(-52, abs=1)
    assert w2 == pytest.approx(404, rel=0.03) and l2 == pytest.approx(-52, abs=1)
