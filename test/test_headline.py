"""The README's headline, from the bags: in the default scenario (lockstep), IDA-PBC attenuates
the main mass's RMS displacement z1 against the passive TMD by at least 10 dB.

tmd-run runs the scenario twice (passive TMD, then IDA-PBC, the same seeded disturbance) and
records each run; the bags are read here with rosbags (a third-party reader, not the
project's analysis code) and the RMS computed here.
"""
import math
import subprocess
import sys

import numpy as np
import pytest

from ros_helpers import ROOT

pytestmark = pytest.mark.timeout(600)
HEADLINE_DB = -10.0  #: at least 10 dB less RMS z1 than the passive TMD (README)


def z1_from_bag(path) -> np.ndarray:
    """Every ground_truth message's main_mass position, in bag order, read with rosbags."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == "/ground_truth"]
        assert conns, f"no /ground_truth in {path}"
        z1 = []
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            z1.append(msg.position[list(msg.name).index("main_mass")])
    return np.asarray(z1)


def test_ida_pbc_attenuates_z1_rms_by_10_db_against_the_passive_tmd(tmp_path):
    out = tmp_path / "headline"
    r = subprocess.run([sys.executable, "-m", "tmd_control.tools.run", "--mode", "lockstep", "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=540)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    passive, ida = z1_from_bag(out / "passive"), z1_from_bag(out / "ida_pbc")
    # lockstep: every step of the scenario's 20 s at 1 kHz is in both bags, the same count
    assert len(passive) == len(ida) and len(passive) >= 19_000, (len(passive), len(ida))
    rms = {name: math.sqrt(np.mean(z ** 2)) for name, z in (("passive", passive), ("ida_pbc", ida))}
    db = 20 * math.log10(rms["ida_pbc"] / rms["passive"])
    print(f"z1 RMS: passive {rms['passive'] * 1e3:.2f} mm, IDA-PBC {rms['ida_pbc'] * 1e3:.2f} mm: {db:+.1f} dB")
    assert db <= HEADLINE_DB, rms
