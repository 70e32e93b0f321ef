"""The recorder as a process: nothing lost in lockstep, crash recovery, clear errors."""
import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from ros_helpers import ROOT, executable, installed_type_hash, wait_for
from tmd_control.recording import cdr
from tmd_control.recording.bag import read_bag

pytestmark = pytest.mark.timeout(120)
CTRL_YAML = f"{ROOT}/config/controller.yaml"
PLANT_YAML = f"{ROOT}/config/plant.yaml"


def test_lockstep_recording_loses_nothing_and_the_run_equals_offline_simulation(procs, tmp_path, hogs):
    """One lockstep run of the three nodes (two CPU hogs): the bag holds every step, as an
    independent reader sees it, and the run is the offline simulation of the same Rig and law."""
    from rosbags.highlevel import AnyReader

    from ros_helpers import yaml_params
    from tmd_control.core.controller import active_from_params
    from tmd_plant_sim.rig import rig_from_params, run_lockstep

    bag = tmp_path / "lock"
    wall_start = time.time_ns()
    rec = procs("tmd-recorder", "-p", f"out:={bag}", "-p", "time:=sim")
    assert wait_for(lambda: "ready" in rec.text(), 15)
    ctrl = procs("tmd-controller", "--params-file", CTRL_YAML, "-p", "control.mode:=lockstep")
    # as tmd-run does: the plant starts once the recorder sees the controller (DDS discovery
    # of one pair of processes can take seconds on a loaded machine)
    assert wait_for(lambda: "matched publisher of /actuator_force" in rec.text(), 20)
    plant = procs("tmd-plant-sim", "--params-file", PLANT_YAML, "-p", "sim.mode:=lockstep", "-p", "sim.duration:=2.0",
                  "-p", "sim.wait_for_recorder:=true")
    assert plant.wait(60) == 0, plant.text()
    ctrl.interrupt()
    assert ctrl.wait(5) == 0
    rec.interrupt()
    assert rec.wait(10) == 0, rec.text()
    wall_end = time.time_ns()
    # 2 s at 1 kHz: 2000 steps; the controller answers each and adds one zero force when it stops
    want = {"/relative_displacement": 2000, "/relative_velocity": 2000, "/ground_truth": 2000,
            "/disturbance_force": 2000, "/clock": 2000, "/actuator_force": 2001, "/design": 1}
    with AnyReader([Path(bag)]) as r:  # an independent reader
        got = {c.topic: c.msgcount for c in r.connections}
        types = {c.topic: c.msgtype for c in r.connections}
        hashes = {c.topic: c.digest for c in r.connections}
        durability = {c.topic: {q.durability.name for q in c.ext.offered_qos_profiles} for c in r.connections}
    assert {k: got[k] for k in want} == want
    assert types["/ground_truth"] == "sensor_msgs/msg/JointState" and types["/clock"] == "rosgraph_msgs/msg/Clock"
    assert hashes == {t: installed_type_hash(ty) for t, ty in types.items()}
    assert "publishers use type hash" not in rec.text()  # the publishers' hashes are the installed ones
    # the publishers' offered QoS, as ros2 bag record stores it: design is latched, the rest volatile
    assert durability["/design"] == {"TRANSIENT_LOCAL"} and durability["/ground_truth"] == {"VOLATILE"}
    meta = yaml.safe_load(open(bag / "metadata.yaml"))["rosbag2_bagfile_information"]
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]} == got
    # simulated time: log time of step k is k ms; publish time is the wall-clock send time
    data = read_bag(str(bag))
    truth = data.messages["/ground_truth"]
    assert [m[0] for m in truth] == [k * 1_000_000 for k in range(2000)]
    assert all(wall_start < m[1] < wall_end for m in truth)
    assert all(a[1] <= b[1] for a, b in zip(truth, truth[1:]))  # sent in step order
    # the run itself (the recorder holds the lockstep plant within sim.recorder_lag steps, so the bag
    # is the whole ground truth however loaded the machine; a listener of the test's own lost steps)
    assert re.search(r"(?<!\d)0 missed commands", plant.text()), plant.text()
    msgs = [cdr.decode_joint_state(raw) for _, _, raw in truth]
    assert [m.stamp_ns for m in msgs] == [k * 1_000_000 for k in range(2000)]
    z1 = np.array([m.position[1] for m in msgs])
    u = np.array([m.effort[1] for m in msgs])
    # offline: the same Rig and the same law, no ROS: the same floats, bit for bit
    pv = {**yaml_params(PLANT_YAML, "tmd_plant_sim"), "sim.mode": "lockstep", "sim.duration": 2.0}
    active = active_from_params(yaml_params(CTRL_YAML, "tmd_controller"))
    off = run_lockstep(rig_from_params(pv), active.law, 2000, active.force_limit)
    assert np.max(np.abs(off.z1)) > 1e-3  # something happened (the force pulse at t = 1 s)
    assert np.array_equal(z1, off.z1)
    assert np.array_equal(u[1:], off.u_applied[:-1])


def test_sigkilled_recorder_leaves_a_recoverable_bag(procs, tmp_path):
    bag = tmp_path / "killed"
    rec = procs("tmd-recorder", "-p", f"out:={bag}", "-p", "flush_period:=0.1")
    assert wait_for(lambda: "ready" in rec.text(), 15)
    plant = procs("tmd-plant-sim", "--params-file", PLANT_YAML, "-p", "sim.wait_for_recorder:=true")
    ctrl = procs("tmd-controller", "--params-file", CTRL_YAML)
    assert wait_for(lambda: os.path.getsize(bag / "killed_0.mcap") > 200_000, 30)
    time.sleep(1.0)
    os.killpg(rec.p.pid, signal.SIGKILL)
    rec.wait(5)
    plant.interrupt()
    ctrl.interrupt()
    data = read_bag(str(bag))
    assert not data.complete and "recovered" in data.note
    n = len(data.messages["/ground_truth"])
    assert n > 1000  # more than a second of the run survived
    # receive time: log time; source (send) time: publish time, a little before it on one host
    lag = np.array([m[0] - m[1] for m in data.messages["/ground_truth"]])
    assert (lag >= 0).all() and np.median(lag) < 50_000_000
    from tmd_control.tools.analyze import analyze

    m, report = analyze(str(bag), out=str(tmp_path / "an"))
    assert not m["complete"] and "cut short" in open(report).read()


def test_unwritable_output_is_a_clear_error(procs):
    rec = procs("tmd-recorder", "-p", "out:=/proc/no/such/bag")
    assert rec.wait(20) == 1
    assert "cannot create bag" in rec.text() and "Traceback" not in rec.text()


def test_sigkilled_recorder_during_a_split_loses_at_most_the_last_chunk_of_the_last_file(procs, tmp_path, hogs):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    bag = tmp_path / "soak"
    rec = procs("tmd-recorder", "-p", f"out:={bag}", "-p", "flush_period:=0.1", "-p", "max_bag_duration:=1")
    assert wait_for(lambda: "ready" in rec.text(), 15)
    ctrl = procs("tmd-controller", "--params-file", CTRL_YAML, "-p", "control.mode:=lockstep")
    assert wait_for(lambda: "matched publisher of /actuator_force" in rec.text(), 20)
    plant = procs("tmd-plant-sim", "--params-file", PLANT_YAML, "-p", "sim.mode:=lockstep", "-p", "sim.duration:=600.0",
                  "-p", "sim.wait_for_recorder:=true")
    assert wait_for(lambda: "matched publisher of /ground_truth" in rec.text(), 30), rec.text()
    # the plant steps once its peers are there: before that the splits (every 1 s, the controller's
    # diagnostics alone) held no ground truth, and a kill then (seen with two hogs) left none to check
    assert wait_for(lambda: "stepping from t = 0" in plant.text(), 30), plant.text()
    n0 = len(os.listdir(bag))  # files made before the plant ran (the controller's diagnostics)
    assert wait_for(lambda: len(os.listdir(bag)) >= n0 + 2, 60), rec.text()  # two splits while the plant ran
    time.sleep(0.5)
    kill_ns = time.time_ns()
    os.killpg(rec.p.pid, signal.SIGKILL)
    rec.wait(5)
    plant.interrupt()
    ctrl.interrupt()
    files = sorted(os.listdir(bag), key=lambda f: int(f.rsplit("_", 1)[1].split(".")[0]))
    assert len(files) >= 3 and "metadata.yaml" not in files
    for name in files[:-1]:  # every closed file is whole: summary read, every chunk CRC checked
        with open(bag / name, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            assert reader.get_summary().statistics.message_count > 0
            assert sum(1 for _ in reader.iter_messages()) == reader.get_summary().statistics.message_count
    data = read_bag(str(bag))
    assert not data.complete and data.note.startswith(files[-1] + " cut short")
    truth = data.messages["/ground_truth"]
    # lockstep: step k is stamped k ms; nothing is missing from the start to the end of what survived
    stamps = np.array([cdr.decode_joint_state(m[2]).stamp_ns for m in truth])
    assert (stamps == np.arange(len(stamps)) * 1_000_000).all()
    # what is lost is the chunk in memory: at most flush_period (0.1 s) of receive time, plus the
    # time the poll loop and the kill took (generous under load)
    print(f"files {len(files)}, recovered {len(truth)} steps, last received {(kill_ns - truth[-1][0]) * 1e-6:.0f} ms "
          "before the kill")
    assert truth[-1][0] > kill_ns - 1_000_000_000
    r = subprocess.run([executable("tmd-reindex"), "--rewrite", str(bag)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    with AnyReader([Path(bag)]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections}["/ground_truth"] == len(truth)


def _step_stamps(data, topic: str) -> np.ndarray:
    """Header stamps [ns] of a recorded topic, in recorded order."""
    return np.array([cdr.decode_stamp(m[2]) for m in data.messages[topic]])


def test_a_stalled_recorder_holds_the_lockstep_plant_and_the_bag_keeps_every_step(procs, tmp_path, hogs):
    # the recorder stopped for 0.7 s: at the plant's speed (1000-3000 steps/s) that is 700-2000 steps,
    # far more than the publishers' queues (100 deep) and the recorder's (1000) hold
    bag = tmp_path / "stalled"
    rec = procs("tmd-recorder", "-p", f"out:={bag}", "-p", "time:=sim")
    assert wait_for(lambda: "ready" in rec.text(), 15)
    ctrl = procs("tmd-controller", "--params-file", CTRL_YAML, "-p", "control.mode:=lockstep")
    assert wait_for(lambda: "matched publisher of /actuator_force" in rec.text(), 20)
    plant = procs("tmd-plant-sim", "--params-file", PLANT_YAML, "-p", "sim.mode:=lockstep", "-p", "sim.duration:=5.0",
                  "-p", "sim.wait_for_recorder:=true")
    assert wait_for(lambda: "matched publisher of /ground_truth" in rec.text(), 30), rec.text()
    time.sleep(0.3)
    os.killpg(rec.p.pid, signal.SIGSTOP)
    time.sleep(0.7)
    plant_ran_on = plant.p.poll() is None
    os.killpg(rec.p.pid, signal.SIGCONT)
    assert plant.wait(90) == 0, plant.text()
    ctrl.interrupt()
    assert ctrl.wait(5) == 0
    rec.interrupt()
    assert rec.wait(10) == 0, rec.text()
    data = read_bag(str(bag))
    assert plant_ran_on  # the stall happened while the plant stepped
    # lockstep: step k is stamped k ms; 5 s at 1 kHz is steps 0..4999 on every plant topic, none missing
    for topic in ("/ground_truth", "/disturbance_force", "/relative_displacement", "/relative_velocity", "/clock"):
        stamps = _step_stamps(data, topic)
        assert len(stamps) == 5000 and (stamps == np.arange(5000) * 1_000_000).all(), (topic, len(stamps))
    # the controller's force for each step, plus its final zero
    assert len(data.messages["/actuator_force"]) == 5001
    assert "lost messages: 0 {}" in rec.text()
    held = re.search(r"(\d+) steps held for the recorder", plant.text())
    print(f"plant held {held.group(1) if held else 0} steps for the recorder")
    assert held and int(held.group(1)) > 0, plant.text()  # the plant did wait for it


def test_a_stalled_recorder_in_realtime_counts_what_it_lost_and_the_plant_never_waits(procs, tmp_path):
    # realtime: a physical plant does not wait; a recorder stopped for 0.8 s (800 steps, more than
    # the publishers' history of 100) loses messages, and must say how many. A process frozen whole
    # (SIGSTOP) no longer drains its shared-memory ports: Fast DDS's publishers then wait in its port
    # health check (1 s timeout, GIL held; up to 2 s measured), so the plant's tick blocks while the
    # recorder is frozen and the physical-time plant catches up after; 0.8 s stays under its
    # sim.max_lag of 2 s (docs/benchmarks.md, faults: "a frozen subscriber process")
    bag = tmp_path / "realtime"
    rec = procs("tmd-recorder", "-p", f"out:={bag}")
    assert wait_for(lambda: "ready" in rec.text(), 15)
    ctrl = procs("tmd-controller", "--params-file", CTRL_YAML)
    assert wait_for(lambda: "matched publisher of /actuator_force" in rec.text(), 20)
    plant = procs("tmd-plant-sim", "--params-file", PLANT_YAML, "-p", "sim.duration:=4.0",
                  "-p", "sim.wait_for_recorder:=true")
    assert wait_for(lambda: "matched publisher of /ground_truth" in rec.text(), 30), rec.text()
    assert wait_for(lambda: "stepping from t = 0" in plant.text(), 30), plant.text()  # peers matched
    time.sleep(0.5)
    os.killpg(rec.p.pid, signal.SIGSTOP)
    time.sleep(0.8)
    os.killpg(rec.p.pid, signal.SIGCONT)
    assert plant.wait(60) == 0, plant.text()
    ctrl.interrupt()
    assert ctrl.wait(5) == 0
    rec.interrupt()
    assert rec.wait(10) == 0, rec.text()
    meta = yaml.safe_load(open(bag / "metadata.yaml"))["rosbag2_bagfile_information"]
    reported = json.loads(meta["custom_data"]["lost_messages"])
    data = read_bag(str(bag))
    for topic in ("/ground_truth", "/disturbance_force"):  # one message per plant step, stamped t0 + k·1 ms
        steps = np.round(np.diff(_step_stamps(data, topic)) / 1_000_000).astype(int)
        assert (steps >= 1).all()
        missing = int((steps - 1).sum())  # the steps between two recorded ones that are not in the bag
        assert missing > 0, topic  # the stall did lose messages ...
        assert reported[topic] == missing, (topic, reported)  # ... and every one is counted
    print(f"lost (reported by the recorder): {reported}")
    assert f"lost messages: {sum(reported.values())}" in rec.text()
    assert "held for the recorder" not in plant.text()


@pytest.mark.parametrize("name, value, expected", [
    ("time", "simm", "time = 'simm': expected one of wall, sim"),
    ("sensor_reliability", "best-effort",
     "sensor_reliability = 'best-effort': expected one of auto, reliable, best_effort"),
])
def test_a_string_outside_the_choices_is_refused_at_start(name, value, expected, tmp_path):
    """The recorder's schema refuses a typo before any bag exists, with the schema's message."""
    from ros_helpers import Ros, overrides
    from tmd_control.ros.recorder_node import RecorderNode

    ros = Ros()
    try:
        with pytest.raises(ValueError) as e:
            RecorderNode(context=ros.context, parameter_overrides=overrides({"out": str(tmp_path / "bag"),
                                                                             name: value}))
    finally:
        ros.close()
    assert str(e.value) == expected and not (tmp_path / "bag").exists()
