"""Both executables started as a user starts them, talking over ROS (plain pytest, no launch)."""
import re
import time

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from ros_helpers import ROOT, Ros, wait_for, yaml_params

pytestmark = pytest.mark.timeout(120)
CTRL_YAML = f"{ROOT}/config/controller.yaml"
PLANT_YAML = f"{ROOT}/config/plant.yaml"


@pytest.fixture
def ros():
    r = Ros()
    yield r
    r.close()


@pytest.mark.parametrize("override, condition", [
    ("design.r1:=-1.0", "r1_positive"),
    ("design.r2:=-0.001", "r2_positive"),
    ("design.r2:=100.0", "Cd_positive_definite"),
    ("design.r2:=0.0001", "sampled_stable"),  # the paper's r2 at 1 kHz: unstable sampled loop
    ("plant.beta1:=10.0", "beta1a_positive"),
])
def test_invalid_design_is_refused_at_startup(procs, override, condition):
    p = procs("tmd-controller", "--params-file", CTRL_YAML, "-p", override)
    assert p.wait(20) == 1
    out = p.text()
    assert condition in out and "will not run an invalid design" in out
    assert "Traceback" not in out


@pytest.mark.parametrize("exe, yaml_file, override, known", [
    ("tmd-controller", CTRL_YAML, "control.force_limt:=5.0", "control.force_limit"),
    ("tmd-plant-sim", PLANT_YAML, "sim.duraton:=1.0", "sim.duration"),
])
def test_undeclared_parameter_is_refused_at_startup(procs, exe, yaml_file, override, known):
    p = procs(exe, "--params-file", yaml_file, "-p", override)
    assert p.wait(20) == 1
    out = p.text()
    assert f"unknown parameter(s) ['{override.split(':=')[0]}']" in out and known in out, out
    assert "Traceback" not in out


def test_skyhook_is_refused_with_the_registry_message(procs):
    from tmd_control.core.law import LAWS

    p = procs("tmd-controller", "--params-file", CTRL_YAML, "-p", "control.law:=skyhook")
    assert p.wait(20) == 1
    assert LAWS["skyhook"].rig_refusal in p.text() and "Traceback" not in p.text()


def test_bad_parameter_type_is_a_clear_error(procs):
    p = procs("tmd-controller", "--params-file", CTRL_YAML, "-p", "plant.m1:=ten")
    assert p.wait(20) == 1
    out = p.text()
    assert "plant.m1" in out and "Traceback" not in out


def test_sigint_publishes_zero_force_and_exits_quickly(procs, ros):
    from rclpy.node import Node

    p = procs("tmd-controller", "--params-file", CTRL_YAML)
    node = ros.add(Node("fake_sensors", context=ros.context))
    pd = node.create_publisher(JointState, "relative_displacement", 10)
    pv = node.create_publisher(JointState, "relative_velocity", 10)
    forces = []
    node.create_subscription(WrenchStamped, "actuator_force", lambda m: forces.append(m.wrench.force.x), 100)
    assert wait_for(lambda: node.count_publishers("actuator_force") > 0, 15)

    def send():
        d = JointState(name=["main_mass", "tmd"], position=[0.01, 0.0])
        d.header.stamp = node.get_clock().now().to_msg()
        v = JointState(name=["main_mass", "tmd"], velocity=[0.0, 0.0])
        v.header.stamp = d.header.stamp
        pd.publish(d)
        pv.publish(v)
    end = time.monotonic() + 10
    while time.monotonic() < end and not (forces and abs(forces[-1]) > 1.0):
        send()
        time.sleep(0.002)
    assert forces and forces[-1] == pytest.approx(-30.27)  # k_delta δ + k_x1 x1 = 2997*(-0.01) - 30*0.01
    for _ in range(50):
        send()
        time.sleep(0.002)
    t0 = time.monotonic()
    p.interrupt()
    assert p.wait(5) == 0
    assert time.monotonic() - t0 < 2.0
    time.sleep(0.3)
    assert forces[-1] == 0.0  # the passive TMD is the last word
    assert "terminate called" not in p.text() and "Traceback" not in p.text()


def test_lockstep_run_equals_offline_simulation(procs, tmp_path, hogs):
    from tmd_control.core.controller import active_from_params
    from tmd_control.recording import cdr
    from tmd_control.recording.bag import read_bag
    from tmd_plant_sim.rig import rig_from_params, run_lockstep

    duration, rate = 3.0, 1000
    # the ground truth as tmd-run records it: the recorder holds the lockstep plant within
    # sim.recorder_lag steps, so no step is lost however loaded the machine (a listener of the
    # test's own lost 14 of 3000 steps under load: the publishers' history wrapped)
    bag = tmp_path / "lockstep"
    rec = procs("tmd-recorder", "-p", f"out:={bag}", "-p", "time:=sim")
    assert wait_for(lambda: "ready" in rec.text(), 15)
    ctrl = procs("tmd-controller", "--params-file", CTRL_YAML, "-p", "control.mode:=lockstep")
    assert wait_for(lambda: "matched publisher of /actuator_force" in rec.text(), 20)
    plant = procs("tmd-plant-sim", "--params-file", PLANT_YAML, "-p", "sim.mode:=lockstep",
                  "-p", f"sim.duration:={duration}", "-p", "sim.wait_for_recorder:=true")
    assert plant.wait(60) == 0, plant.text()
    ctrl.interrupt()
    assert ctrl.wait(5) == 0
    rec.interrupt()
    assert rec.wait(10) == 0, rec.text()
    assert re.search(r"(?<!\d)0 missed commands", plant.text()), plant.text()
    truth = [cdr.decode_joint_state(raw) for _, _, raw in read_bag(str(bag)).messages["/ground_truth"]]
    stamps = np.array([m.stamp_ns for m in truth])
    assert np.array_equal(stamps, np.arange(int(duration * rate)) * 1_000_000)
    z1 = np.array([m.position[1] for m in truth])
    u = np.array([m.effort[1] for m in truth])
    # offline: the same Rig and the same law, no ROS: the same floats, bit for bit
    pv = {**yaml_params(PLANT_YAML, "tmd_plant_sim"), "sim.mode": "lockstep", "sim.duration": duration}
    active = active_from_params(yaml_params(CTRL_YAML, "tmd_controller"))
    off = run_lockstep(rig_from_params(pv), active.law, int(duration * rate), active.force_limit)
    assert np.max(np.abs(off.z1)) > 1e-3  # something happened
    assert np.array_equal(z1, off.z1)
    assert np.array_equal(u[1:], off.u_applied[:-1])


def _realtime_rms(procs, ros, law, seconds=6.0):
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message

    node = ros.add(Node(f"truth_{law}", context=ros.context))
    raw = []  # serialized messages: the callback only stores them, decoding comes after the run
    sub = node.create_subscription(JointState, "ground_truth", raw.append,
                                   QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE), raw=True)
    plant = procs("tmd-plant-sim", "--params-file", PLANT_YAML, "-p", f"sim.duration:={seconds}")
    assert wait_for(lambda: sub.get_publisher_count() > 0, 15)  # the plant waits for the controller
    ctrl = procs("tmd-controller", "--params-file", CTRL_YAML, "-p", f"control.law:={law}")
    assert plant.wait(seconds + 30) == 0, plant.text()
    ctrl.interrupt()
    assert ctrl.wait(5) == 0
    msgs = [deserialize_message(b, JointState) for b in raw]
    assert len(msgs) > 0.8 * seconds * 1000, len(msgs)
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs])
    z = np.array([m.position[1] for m in msgs])
    z = z[stamps - stamps[0] > 1.0]  # after the first force pulse starts (t = 1 s)
    ros.executor.remove_node(node)
    return float(np.sqrt(np.mean(z ** 2)))


def test_realtime_run_reduces_vibration_against_passive(procs, ros):
    passive = _realtime_rms(procs, ros, "passive")
    ida = _realtime_rms(procs, ros, "ida_pbc")
    # the offline lockstep model of the same runs (Rig + law, t > 1 s): 0.0401 m vs 0.00588 m RMS
    # (ratio 0.147); realtime adds a sample of delay and jitter, so allow some room
    assert passive == pytest.approx(0.0401, rel=0.15)
    assert ida / passive < 0.3, (ida, passive)


def test_plant_reports_divergence_and_bad_disturbance(procs):
    p = procs("tmd-plant-sim", "--params-file", PLANT_YAML, "-p", "sim.wait_for_controller:=0.0",
              "-p", "sim.initial_state:=[2000000.0, 0.0, 0.0, 0.0]")
    assert p.wait(20) == 1
    assert "diverged" in p.text() and "Traceback" not in p.text()
    p = procs("tmd-plant-sim", "--params-file", PLANT_YAML,
              "-p", 'disturbance.floor:="{type: step, amplitude: 0.01}"')
    assert p.wait(20) == 1
    assert "floor needs a finite velocity" in p.text() and "Traceback" not in p.text()
    p = procs("tmd-plant-sim", "--params-file", PLANT_YAML, "-p", "disturbance.floor:={type: step}")
    assert p.wait(20) == 1
    assert "quote strings holding braces" in p.text() and "Traceback" not in p.text()
