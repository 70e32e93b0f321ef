"""Parameter files as a user gives them, under a namespace: the shipped files match the nodes in any
namespace, and a controller whose file matched nothing refuses to start (no built-in design)."""
import json

import pytest
import yaml
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from ros_helpers import ROOT, wait_for

pytestmark = pytest.mark.timeout(120)
CTRL_YAML = f"{ROOT}/config/controller.yaml"
PLANT_YAML = f"{ROOT}/config/plant.yaml"
MISSING = "no value for plant.m1, plant.m2, plant.k1, plant.k2, plant.c1, plant.c2, design.r1, design.r2, design.c1a"


def test_a_namespaced_controller_runs_the_files_design(procs, ros):
    """`tmd-controller --ros-args -r __ns:=/rig1 --params-file config/controller.yaml`: the design topic
    (latched) says the file's design (c1a = 100, k1a = 40, c4a = -2 given, not the recommended ones)."""
    from rclpy.node import Node

    p = procs("tmd-controller", "-r", "__ns:=/rig1", "--params-file", CTRL_YAML, "-p", "control.mode:=lockstep")
    node = ros.add(Node("watcher", namespace="/rig1", context=ros.context))
    got = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(String, "design", lambda m: got.append(json.loads(m.data)), qos)
    assert wait_for(lambda: got, 60), p.text()
    design = got[-1]["design"]
    assert (design["c1a"], design["k1a"], design["c4a"], design["r2"]) == (100.0, 40.0, -2.0, 0.001)
    assert got[-1]["plant"]["k2"] == 3.0 and got[-1]["valid"]
    assert wait_for(lambda: "design valid: r1=1 r2=0.001 c1a=100" in p.text(), 30), p.text()  # logged after


@pytest.mark.parametrize("key", ["tmd_controller", "/rig2/tmd_controller", None])
def test_a_controller_whose_file_matches_nothing_refuses_to_start(procs, tmp_path, key):
    """A file keyed for the root namespace or another rig, or no file at all: exit 1, one message that names
    the missing parameters and the keys that would match, no traceback."""
    args = ["-r", "__ns:=/rig1"]
    if key is not None:
        doc = yaml.safe_load(open(CTRL_YAML))
        path = tmp_path / "ctrl.yaml"
        path.write_text(yaml.safe_dump({key: doc["/**/tmd_controller"]}))
        args += ["--params-file", str(path)]
    p = procs("tmd-controller", *args)
    assert p.wait(60) == 1, p.text()
    out = p.text()
    assert MISSING in out, out
    assert "under the key '/**/tmd_controller' or its full name '/rig1/tmd_controller'" in out
    assert "Traceback" not in out and "design valid" not in out


def test_the_simulated_plant_says_which_values_it_was_given(procs):
    """It keeps its built-in plant, but its log lists the values that came from the file (and -p)."""
    p = procs("tmd-plant-sim", "-r", "__ns:=/rig1", "--params-file", PLANT_YAML, "-p", "sim.duration:=0.5",
              "-p", "sim.wait_for_controller:=0.0")
    assert p.wait(60) == 0, p.text()
    line = next(ln for ln in p.text().splitlines() if "parameters given:" in ln)
    for given in ("plant.m1=10.0", "sim.peer_wait=1.0", "sim.duration=0.5", "disturbance.floor="):
        assert given in line, line
    assert "sim.recorder_lag" not in line  # not in the file: the built-in value, not listed
