"""The recorder as a process: nothing lost in lockstep, crash recovery, clear errors."""
import os
import signal
import time
from pathlib import Path

import pytest
import yaml

from ros_helpers import ROOT, wait_for
from tmd_control.recording.bag import read_bag

pytestmark = pytest.mark.timeout(120)
CTRL_YAML = f"{ROOT}/config/controller.yaml"
PLANT_YAML = f"{ROOT}/config/plant.yaml"


def test_lockstep_recording_loses_nothing(procs, tmp_path):
    from rosbags.highlevel import AnyReader

    bag = tmp_path / "lock"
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
    # 2 s at 1 kHz: 2000 steps; the controller answers each and adds one zero force when it stops
    want = {"/relative_displacement": 2000, "/relative_velocity": 2000, "/ground_truth": 2000,
            "/disturbance_force": 2000, "/clock": 2000, "/actuator_force": 2001, "/design": 1}
    with AnyReader([Path(bag)]) as r:  # an independent reader
        got = {c.topic: c.msgcount for c in r.connections}
        types = {c.topic: c.msgtype for c in r.connections}
    assert {k: got[k] for k in want} == want
    assert types["/ground_truth"] == "sensor_msgs/msg/JointState" and types["/clock"] == "rosgraph_msgs/msg/Clock"
    meta = yaml.safe_load(open(bag / "metadata.yaml"))["rosbag2_bagfile_information"]
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]} == got
    # simulated time: log time of step k is k ms
    data = read_bag(str(bag))
    assert [m[0] for m in data.messages["/ground_truth"][:3]] == [0, 1_000_000, 2_000_000]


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
    from tmd_control.tools.analyze import analyze

    m, report = analyze(str(bag), out=str(tmp_path / "an"))
    assert not m["complete"] and "cut short" in open(report).read()


def test_unwritable_output_is_a_clear_error(procs):
    rec = procs("tmd-recorder", "-p", "out:=/proc/no/such/bag")
    assert rec.wait(20) == 1
    assert "cannot create bag" in rec.text() and "Traceback" not in rec.text()
