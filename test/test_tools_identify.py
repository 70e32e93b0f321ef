"""tmd-identify on bags: table/JSON, the parameter file tmd-design reads, the plot, refusals."""
import json
import os

import numpy as np
import pytest

from identify_helpers import PAPER, excitation_run, with_noise, write_bag
from tmd_control.core.design import make_design
from tmd_control.core.params import config_from_dict, load_yaml
from tmd_control.tools import identify as tool

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRUTH = {"m1": 10.0, "m2": 0.2, "k1": 10.0, "k2": 3.0, "c1": 10.0, "c2": 2.0}


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """A noisy identification run at 100 Hz, as the recorder writes it (ground_truth is garbage)."""
    path = str(tmp_path_factory.mktemp("id") / "run")
    write_bag(path, with_noise(excitation_run(PAPER, 200.0, rate_hz=100.0), seed=2))
    return path


def test_json_out_and_plot(bag, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)  # the default --design is config/controller.yaml
    out, plot = str(tmp_path / "plant.yaml"), str(tmp_path / "bode.png")
    assert tool.main([bag, "--json", "--out", out, "--plot", plot]) == 0
    d = json.loads(capsys.readouterr().out)
    for name, true in TRUTH.items():
        p = d["parameters"][name]
        assert abs(p["estimate"] / true - 1) < 0.03
        assert p["ci95"][0] < p["estimate"] < p["ci95"][1]
    assert d["fit"]["coherence_mean"]["x1"] > 0.99
    with open(plot, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    params = load_yaml(out)  # the controller's layout: tmd_controller: ros__parameters: plant: ...
    for name, true in TRUTH.items():
        assert abs(params["plant"][name] / true - 1) < 0.03
    design = make_design(config_from_dict(params))  # tmd-design reads it directly
    assert design.valid
    shipped = load_yaml(os.path.join(ROOT, "config", "controller.yaml"))
    # the design rule is carried over: c4a/c2 and k1a/k1 as in the shipped file
    assert params["design"]["c4a"] / params["plant"]["c2"] == pytest.approx(
        shipped["design"]["c4a"] / shipped["plant"]["c2"])
    assert params["design"]["k1a"] / params["plant"]["k1"] == pytest.approx(
        shipped["design"]["k1a"] / shipped["plant"]["k1"])


def test_table(bag, capsys):
    assert tool.main([bag, "--no-plot"]) == 0
    text = capsys.readouterr().out
    for word in ("m1", "c2", "tau", "95 % interval", "coherence", "normalised residual"):
        assert word in text


def test_missing_topic_is_refused(tmp_path, capsys):
    path = str(tmp_path / "novel")
    rec = excitation_run(PAPER, 2.0, rate_hz=50.0)
    write_bag(path, rec, topics=("relative_displacement", "actuator_force"))
    assert tool.main([path, "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert "relative_velocity" in err and "Traceback" not in err


def test_non_periodic_reference_bag_is_refused(capsys):
    assert tool.main([os.path.join(ROOT, "bags", "reference"), "--no-plot"]) == 2
    assert "does not repeat" in capsys.readouterr().err


def test_unreadable_bag(tmp_path, capsys):
    assert tool.main([str(tmp_path / "nothing"), "--no-plot"]) == 1
    assert "cannot read bag" in capsys.readouterr().err
