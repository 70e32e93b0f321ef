"""Two rigs on one machine, under /rig1 and /rig2, started at once: no cross-talk (issue 19).

Lockstep is deterministic, so each rig's bag must hold exactly the offline simulation of
the same Rig and law (what a single run gives: test_nodes_processes), whatever the other
rig does. Rig 1 uses the two sensor topics, rig 2 the one-JointState form (plant
``sim.sensor_form``, controller ``input.form``); recorder, tmd-analyze and tmd-replay read both.
"""
import numpy as np
import pytest
import yaml

from ros_helpers import ROOT, wait_for, yaml_params

pytestmark = pytest.mark.timeout(240)
CTRL_YAML = f"{ROOT}/config/controller.yaml"
PLANT_YAML = f"{ROOT}/config/plant.yaml"
DURATION, RATE = 2.0, 1000


def any_namespace_params(path) -> str:
    """config/controller.yaml and plant.yaml in one file keyed /**/<node>: it matches in any namespace."""
    doc = {}
    for src in (CTRL_YAML, PLANT_YAML):
        with open(src) as f:
            doc.update({f"/**/{k.rpartition('/')[2]}": v for k, v in yaml.safe_load(f).items()})
    path.write_text(yaml.safe_dump(doc))
    return str(path)


def start_rig(procs, ns, params, bag, form):
    """Recorder, lockstep controller and plant under ``ns``, as a user starts them by hand."""
    rec = procs("tmd-recorder", "-r", f"__ns:={ns}", "-p", f"out:={bag}", "-p", "time:=sim")
    ctrl = procs("tmd-controller", "-r", f"__ns:={ns}", "--params-file", params, "-p", "control.mode:=lockstep",
                 "-p", f"input.form:={form}")
    return rec, ctrl


def offline():
    from tmd_control.core.controller import active_from_params
    from tmd_plant_sim.rig import rig_from_params, run_lockstep

    pv = {**yaml_params(PLANT_YAML, "tmd_plant_sim"), "sim.mode": "lockstep", "sim.duration": DURATION}
    active = active_from_params(yaml_params(CTRL_YAML, "tmd_controller"))
    return run_lockstep(rig_from_params(pv), active.law, int(DURATION * RATE), active.force_limit)


def test_two_namespaced_rigs_do_not_cross_talk(procs, tmp_path):
    from tmd_control.recording import cdr
    from tmd_control.recording.bag import read_bag
    from tmd_control.recording.rundata import load
    from tmd_control.tools.analyze import metrics
    from tmd_control.tools.replay import replay_recorded

    params = any_namespace_params(tmp_path / "rig.yaml")
    rigs = {"/rig1": "two_topics", "/rig2": "joint_states"}
    started = {ns: start_rig(procs, ns, params, tmp_path / ns[1:], form) for ns, form in rigs.items()}
    for ns, (rec, _) in started.items():
        assert wait_for(lambda: f"matched publisher of {ns}/actuator_force" in rec.text(), 30), rec.text()
    plants = {ns: procs("tmd-plant-sim", "-r", f"__ns:={ns}", "--params-file", params, "-p", "sim.mode:=lockstep",
                        "-p", f"sim.duration:={DURATION}", "-p", "sim.wait_for_recorder:=true",
                        "-p", f"sim.sensor_form:={form}",
                        # six nodes on a loaded 2-core machine stall for over a second at times: a
                        # late force must be waited for, not missed (a miss would change the run)
                        "-p", "sim.peer_wait:=10.0") for ns, form in rigs.items()}
    for plant in plants.values():
        assert plant.wait(120) == 0, plant.text()
        assert "0 missed commands" in plant.text(), plant.text()
    for rec, ctrl in started.values():
        ctrl.interrupt()
        assert ctrl.wait(10) == 0, ctrl.text()
        rec.interrupt()
        assert rec.wait(10) == 0, rec.text()
    off = offline()
    assert np.max(np.abs(off.z1)) > 1e-3  # something happened
    attenuation = {}
    for ns, form in rigs.items():
        bag = read_bag(str(tmp_path / ns[1:]))
        own = {t for t in bag.messages if t != "/diagnostics"}
        assert own and all(t.startswith(ns + "/") for t in own), sorted(bag.messages)
        sensors = {f"{ns}/relative_displacement", f"{ns}/relative_velocity"} if form == "two_topics" \
            else {f"{ns}/joint_states"}
        assert sensors <= own and f"{ns}/clock" in own
        for _, _, raw in bag.messages.get("/diagnostics", []):  # both rigs' entries, each naming its node
            assert b"/rig1/tmd_" in raw or b"/rig2/tmd_" in raw
        truth = [cdr.decode_joint_state(raw) for _, _, raw in bag.messages[f"{ns}/ground_truth"]]
        assert [m.stamp_ns for m in truth] == list(range(0, int(DURATION * RATE) * 1_000_000, 1_000_000))
        z1 = np.array([m.position[1] for m in truth])
        u = np.array([m.effort[1] for m in truth])
        assert np.array_equal(z1, off.z1) and np.array_equal(u[1:], off.u_applied[:-1])  # bit for bit
        run = load(str(tmp_path / ns[1:]))
        replay = replay_recorded(run)
        assert replay["replayed"] >= int(DURATION * RATE) - 1 and replay["max_abs_difference_N"] < 1e-9, replay
        a = metrics(run, [])["attenuation"]["vs offline open-loop simulation of the recorded disturbance"]
        attenuation[ns] = a["z1_rms_db"]
    assert attenuation["/rig1"] == attenuation["/rig2"] < -3.0, attenuation
