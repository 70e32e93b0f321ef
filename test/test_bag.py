"""Bags: what rosbag2 and an independent reader (rosbags) expect, and crash recovery."""
import os
import subprocess
import sys

import pytest
import yaml

from ros_helpers import ROOT
from tmd_control.recording import cdr
from tmd_control.recording.bag import BagError, BagWriter, message_definition, read_bag


def test_message_definition_has_every_dependency_once():
    text = message_definition("geometry_msgs/msg/WrenchStamped")
    blocks = text.split("\n" + "=" * 80 + "\n")
    assert blocks[0].startswith("# A wrench with reference coordinate frame and timestamp")
    names = [b.splitlines()[0] for b in blocks[1:]]
    # depth-first in sorted order: Wrench (→ Vector3), then Header (→ Time)
    assert names == ["MSG: geometry_msgs/Wrench", "MSG: geometry_msgs/Vector3", "MSG: std_msgs/Header",
                     "MSG: builtin_interfaces/Time"]
    with open(os.path.join(os.environ["AMENT_PREFIX_PATH"].split(":")[0], "share/std_msgs/msg/Header.msg")) as f:
        assert blocks[3].split("\n", 1)[1] == f.read()  # the file's text, comments included


def _write_sample_bag(path, n=500):
    with BagWriter(str(path)) as w:
        w.add_topic("/relative_displacement", "sensor_msgs/msg/JointState")
        w.add_topic("/actuator_force", "geometry_msgs/msg/WrenchStamped")
        w.add_topic("/design", "std_msgs/msg/String", latched=True)
        for k in range(n):
            t = 1_000_000_000 + k * 1_000_000
            w.write("/relative_displacement", cdr.encode_joint_state(t, ["main_mass", "tmd"], [k * 1e-3, 0.0]), t, t)
            w.write("/actuator_force", cdr.encode_wrench_stamped(t, (-k * 0.1, 0, 0), frame_id="main_mass"),
                    t + 300_000, t)
        w.write("/design", b"\x00\x01\x00\x00\x03\x00\x00\x00{}\x00", t, t)


def test_bag_opens_in_rosbags_with_types_and_counts(tmp_path):
    from pathlib import Path

    from rosbags.highlevel import AnyReader

    bag = tmp_path / "sample"
    _write_sample_bag(bag)
    with AnyReader([Path(bag)]) as r:
        counts = {c.topic: (c.msgtype, c.msgcount) for c in r.connections}
        assert counts == {"/relative_displacement": ("sensor_msgs/msg/JointState", 500),
                          "/actuator_force": ("geometry_msgs/msg/WrenchStamped", 500),
                          "/design": ("std_msgs/msg/String", 1)}
        conn = [c for c in r.connections if c.topic == "/actuator_force"]
        msgs = [(t, r.deserialize(raw, c.msgtype)) for c, t, raw in r.messages(connections=conn)]
        assert msgs[7][1].wrench.force.x == pytest.approx(-0.7) and msgs[7][1].header.frame_id == "main_mass"
        assert msgs[7][0] == 1_000_000_000 + 7_000_000 + 300_000  # log time = receive time
        qos = [c for c in r.connections if c.topic == "/design"][0].ext.offered_qos_profiles
        assert "transient_local" in str(qos) or getattr(qos[0], "durability", None) is not None


def test_metadata_matches_the_file(tmp_path):
    bag = tmp_path / "sample"
    _write_sample_bag(bag)
    meta = yaml.safe_load(open(bag / "metadata.yaml"))["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap" and meta["ros_distro"] == "jazzy"
    assert meta["relative_file_paths"] == ["sample_0.mcap"]
    assert meta["message_count"] == 1001
    assert meta["starting_time"]["nanoseconds_since_epoch"] == 1_000_000_000
    assert meta["duration"]["nanoseconds"] == 499 * 1_000_000 + 300_000
    per_topic = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    data = read_bag(str(bag))
    assert per_topic == {k: len(v) for k, v in data.messages.items()}
    for key in ("compression_format", "compression_mode", "files", "custom_data"):
        assert key in meta


def test_existing_bag_and_unwritable_folder_are_clear_errors(tmp_path):
    bag = tmp_path / "sample"
    _write_sample_bag(bag, n=5)
    with pytest.raises(BagError, match="exists already"):
        BagWriter(str(bag))
    with pytest.raises(BagError, match="cannot create bag"):
        BagWriter("/proc/not_here/bag")


KILLED_WRITER = """
import os, sys, time
from tmd_control.recording import cdr
from tmd_control.recording.bag import BagWriter
w = BagWriter(sys.argv[1], flush_s=0.05)
w.add_topic("/relative_displacement", "sensor_msgs/msg/JointState")
for k in range(4000):
    t = k * 1_000_000
    w.write("/relative_displacement", cdr.encode_joint_state(t, ["main_mass", "tmd"], [k, 0.0]), t, t)
    if k == 3000:
        w.flush()
        os.kill(os.getpid(), 9)  # SIGKILL: no finish(), no footer
"""


def test_sigkilled_writer_leaves_a_recoverable_file(tmp_path):
    bag = tmp_path / "killed"
    r = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(bag)], cwd=ROOT, timeout=60)
    assert r.returncode == -9
    assert not (bag / "metadata.yaml").exists()
    data = read_bag(str(bag))
    assert not data.complete and "recovered" in data.note or "chunks" in data.note
    got = data.messages["/relative_displacement"]
    assert len(got) == 3001  # everything up to the last flushed chunk
    assert [cdr.decode_joint_state(b).position[0] for _, _, b in got[:3]] == [0.0, 1.0, 2.0]


def test_not_an_mcap_and_nothing_recoverable_are_errors(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello")
    with pytest.raises(BagError, match="not an MCAP file"):
        read_bag(str(junk))
    cut = tmp_path / "cut.mcap"
    _write_sample_bag(tmp_path / "whole", n=50)
    cut.write_bytes((tmp_path / "whole" / "whole_0.mcap").read_bytes()[:200])
    with pytest.raises(BagError, match="nothing to recover"):
        read_bag(str(cut))


def test_disk_full_is_a_clear_error(tmp_path):
    """A full disk (here /dev/full under the bag's file descriptor) stops the writer loudly."""
    w = BagWriter(str(tmp_path / "full"), flush_s=0.0)
    w.add_topic("/relative_displacement", "sensor_msgs/msg/JointState")
    full = os.open("/dev/full", os.O_WRONLY)
    os.dup2(full, w.f.fileno())
    with pytest.raises(BagError, match="No space left on device; the recording stops"):
        for k in range(100):
            w.write("/relative_displacement", cdr.encode_joint_state(k, ["main_mass", "tmd"], [0.0, 0.0]), k)
    os.close(full)
