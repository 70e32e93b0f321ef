"""tmd-analyze and tmd-replay on the shipped reference bag (a lockstep chirp run)."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from ros_helpers import ROOT, flatten, yaml_params
from tmd_control.recording import cdr
from tmd_control.recording.bag import BagWriter

REF = f"{ROOT}/bags/reference"
SCENARIO = f"{ROOT}/config/reference.yaml"


@pytest.fixture(scope="module")
def analysed(tmp_path_factory):
    from tmd_control.tools.analyze import analyze

    out = tmp_path_factory.mktemp("ref")
    m, report = analyze(REF, out=str(out))
    return m, report, out


def offline(law):
    """The reference scenario through the Rig and the law, without ROS or the bag."""
    from tmd_control.core.controller import active_from_params
    from tmd_plant_sim.rig import rig_from_params, run_lockstep

    a = active_from_params({**yaml_params(SCENARIO, "tmd_controller"), "control.law": law})
    return run_lockstep(rig_from_params(yaml_params(SCENARIO, "tmd_plant_sim")), a.law, 6000, a.force_limit)


def test_reference_metrics(analysed):
    m, report, out = analysed
    assert m["complete"] and m["missing_topics"] == []
    counts = m["message_counts"]
    assert counts["/ground_truth"] == counts["/relative_displacement"] == 6000  # 6 s at 1 kHz
    assert counts["/actuator_force"] == 6001  # one per step, and zero force at stop
    ida = offline("ida_pbc")
    assert m["z1"]["rms"] == pytest.approx(np.sqrt(np.mean(ida.z1 ** 2)), rel=1e-9)
    assert m["u"]["peak"] == pytest.approx(np.max(np.abs(ida.u_cmd)), rel=1e-9)
    # attenuation against the passive TMD under the same chirp, from the offline Rig
    passive = offline("passive")
    want = np.sqrt(np.mean(ida.z1 ** 2)) / np.sqrt(np.mean(passive.z1 ** 2))
    got = m["attenuation"]["vs offline open-loop simulation of the recorded disturbance"]["z1_rms_ratio"]
    assert got == pytest.approx(want, rel=0.01)
    t = m["timing"]
    assert t["log_time_is_sim_time"] and t["achieved_rate_hz"] == pytest.approx(1000.0, rel=1e-3)
    assert m["design"]["gains"]["k_x1"] == pytest.approx(10 - 40.0)  # k1 - r1 k1a
    assert json.load(open(out / "metrics.json"))["z1"]["rms"] == m["z1"]["rms"]
    text = open(report).read()
    for png in ("time_history.png", "frf.png", "timing.png"):
        assert f"]({png})" in text and (out / png).stat().st_size > 20000


def test_frf_agrees_with_sampled_data_model(analysed):
    """Stated tolerance: median 1 dB, worst 2 dB, over the excited bins with coherence > 0.9."""
    a = analysed[0]["frf"]["F"]
    assert a["bins_with_coherence_over_0.9"] >= 20
    assert a["band_hz"][0] < 10 and a["band_hz"][1] >= 30  # the chirp sweeps 1-40 Hz
    assert a["median_abs_error_db"] < 1.0 and a["max_abs_error_db"] < 2.0


def test_passivity_in_the_unforced_tail(analysed):
    p = analysed[0]["passivity"]
    (seg,) = p["segments"]
    assert p["storage"] == "Hd" and seg["t_start_s"] == pytest.approx(5.0, abs=0.01)
    assert seg["end_over_start"] < 1.0 and seg["steps_increasing_fraction"] < 0.01


def _replay(*args):
    return subprocess.run([sys.executable, "-m", "tmd_control.tools.replay", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_replay_reproduces_the_recorded_forces(tmp_path):
    r = _replay(REF, "--json", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["replayed"] == 6000 and res["max_abs_difference_N"] <= 1e-12


def test_replay_with_new_parameters(tmp_path):
    r = _replay(REF, "--params", f"{ROOT}/config/controller.yaml", "--json", "--out", str(tmp_path))
    assert r.returncode == 0 and json.loads(r.stdout)["rms_difference_N"] < 1e-12  # same design: same forces
    bad = tmp_path / "bad.yaml"
    bad.write_text(open(f"{ROOT}/config/controller.yaml").read().replace("r2: 0.001", "r2: 0.0001"))
    r = _replay(REF, "--params", str(bad), "--out", str(tmp_path))
    assert r.returncode == 2 and "INVALID" in r.stdout and "sampled_stable" in r.stderr
    assert (tmp_path / "replay.png").stat().st_size > 10000


def test_analyze_cli_errors_and_foreign_bags(tmp_path):
    r = subprocess.run([sys.executable, "-m", "tmd_control.tools.analyze", str(tmp_path / "nope")], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "does not exist" in r.stderr and "Traceback" not in r.stderr
    bag = tmp_path / "foreign"
    with BagWriter(str(bag)) as w:  # another robot's bag: one of our topics and one unknown
        w.add_topic("/other_robot/odom_like", "sensor_msgs/msg/JointState")
        w.add_topic("/ns/relative_displacement", "sensor_msgs/msg/JointState")
        for k in range(100):
            w.write("/other_robot/odom_like", cdr.encode_joint_state(k, ["a"], [1.0]), k)
            w.write("/ns/relative_displacement", cdr.encode_joint_state(k, ["main_mass", "tmd"], [0.1, 0.2]), k)
    r = subprocess.run([sys.executable, "-m", "tmd_control.tools.analyze", str(bag), "--json", "--out",
                        str(tmp_path / "an")], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    assert "ground_truth" in m["missing_topics"] and "relative_displacement" not in m["missing_topics"]
    assert math.isclose(m["duration_s"], 99e-9)
    assert flatten({"a": {"b": 1}}) == {"a.b": 1}


def test_plot_envelope_keeps_every_bins_extremes_in_time_order():
    from tmd_control.tools.analysis_report import envelope

    t = np.arange(100_000) * 1e-3
    y = np.sin(t * 7.0) + (t == 50.0) * 5.0  # a one-sample spike
    te, ye = envelope(t, y, bins=1000)
    assert len(te) == 2000 and np.all(np.diff(te) >= 0)
    assert ye.max() == y.max() and ye.min() == y.min()  # the spike and the troughs survive
    chunks = np.array_split(np.arange(len(y)), 1000)  # the bins as linspace edges cut them (100 each)
    assert all(ye[2 * i:2 * i + 2].max() == y[c].max() and ye[2 * i:2 * i + 2].min() == y[c].min()
               for i, c in enumerate(chunks))
    short = np.arange(10.0)
    assert envelope(short, short)[1] is short


def test_offline_open_loop_places_lost_messages_by_their_stamps():
    """A recorder that lost messages (realtime) leaves gaps: the open-loop comparison must use
    every force it has, each at its own stamp. Reference: the passive rig run offline (the
    reference scenario without ROS or the bag); before, unequal counts silently set F = 0 and
    the ground truth was placed by index (a ratio of 30.6 instead of 1 was seen)."""
    from dataclasses import replace

    from tmd_control.recording.rundata import Series, load
    from tmd_control.tools.analyze import design_from_json, offline_open_loop

    run = load(REF)
    design = design_from_json(run.design)

    def drop(s, idx):
        keep = np.ones(len(s), bool)
        keep[idx] = False
        return Series(s.stamp[keep], s.log_time[keep], {k: v[keep] for k, v in s.values.items()}), keep

    g, kept = drop(run.series["ground_truth"], [1000, 2500, 2501, 2502])
    f, _ = drop(run.series["disturbance_force"], [300, 4000])  # the chirp's force: 5998 of 6000
    lossy = replace(run, series={**run.series, "ground_truth": g, "disturbance_force": f})
    passive = offline("passive").z1[:6000]
    rms = np.sqrt(np.mean(passive ** 2))
    for r, want in ((run, passive), (lossy, passive[kept])):
        z1 = offline_open_loop(r, design)
        assert len(z1) == len(want)
        assert np.max(np.abs(z1 - want)) < 0.01 * rms, np.max(np.abs(z1 - want)) / rms
    no_force = replace(run, series={k: v for k, v in run.series.items() if k != "disturbance_force"})
    assert offline_open_loop(no_force, design) is None  # not a run without force: not available
