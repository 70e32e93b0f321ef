"""The README's headline, from the bags: in the default scenario (lockstep), IDA-PBC attenuates
the main mass's RMS displacement z1 against the passive TMD by at least 10 dB.

The default scenario is run twice with tmd-run (passive TMD and IDA-PBC, the same seeded
disturbance), the two runs at once, each in a namespace of its own (lockstep is deterministic
and a namespace changes no number: test_tmd_run, test_rigs), each recorded; the bags are read
here with rosbags (a third-party reader, not the project's analysis code) and the RMS computed here.
"""
import math
import subprocess
import sys

import numpy as np
import pytest

from ros_helpers import ROOT

pytestmark = pytest.mark.timeout(600)
HEADLINE_DB = -10.0  #: at least 10 dB less RMS z1 than the passive TMD (README)


def z1_from_bag(path, topic="/ground_truth") -> np.ndarray:
    """Every ``topic`` message's main_mass position, in bag order, read with rosbags."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        assert conns, f"no {topic} in {path}"
        z1 = []
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            z1.append(msg.position[list(msg.name).index("main_mass")])
    return np.asarray(z1)


def test_ida_pbc_attenuates_z1_rms_by_10_db_against_the_passive_tmd(tmp_path):
    import yaml

    from tmd_control.core.scenario import as_param_file, default_scenario

    runs = {}
    for law in ("passive", "ida_pbc"):  # tmd-run's own comparison, one law per run, both at once
        doc = default_scenario()
        doc["tmd_controller"]["ros__parameters"]["control"]["law"] = law
        scenario = tmp_path / f"{law}.yaml"
        scenario.write_text(yaml.safe_dump(as_param_file(doc), sort_keys=False))
        runs[law] = subprocess.Popen([sys.executable, "-m", "tmd_control.tools.run", str(scenario), "--mode",
                                      "lockstep", "--namespace", f"/{law}", "--out", str(tmp_path / law)],
                                     cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        for p in runs.values():
            text = p.communicate(timeout=540)[0]
            assert p.returncode == 0, text[-3000:]
    finally:
        for p in runs.values():
            if p.poll() is None:
                p.kill()
                p.wait(10)
    passive, ida = (z1_from_bag(tmp_path / law / "run", f"/{law}/ground_truth") for law in ("passive", "ida_pbc"))
    # lockstep: every step of the scenario's 20 s at 1 kHz is in both bags (config/run_default.yaml, plant.yaml)
    assert (len(passive), len(ida)) == (20_000, 20_000)
    rms = {name: math.sqrt(np.mean(z ** 2)) for name, z in (("passive", passive), ("ida_pbc", ida))}
    db = 20 * math.log10(rms["ida_pbc"] / rms["passive"])
    print(f"z1 RMS: passive {rms['passive'] * 1e3:.2f} mm, IDA-PBC {rms['ida_pbc'] * 1e3:.2f} mm: {db:+.1f} dB")
    assert db <= HEADLINE_DB, rms
