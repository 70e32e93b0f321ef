"""tmd-reindex: a killed, split recording gets its metadata.yaml and opens in every reader."""
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from ros_helpers import ROOT, executable
from tmd_control.recording.bag import read_bag

pytestmark = pytest.mark.timeout(120)

# 1 kHz samples, a new file every 0.5 s of log time; killed (no finish) 1.2 s in, right after a
# flush: files 0 and 1 are whole, file 2 holds 0.2 s of flushed chunks and then a cut
KILLED_SPLIT_WRITER = """
import os, sys
from tmd_control.recording import cdr
from tmd_control.recording.bag import BagWriter
w = BagWriter(sys.argv[1], flush_s=1e9, max_bag_duration=0.5)
w.add_topic("/relative_displacement", "sensor_msgs/msg/JointState")
w.add_topic("/design", "std_msgs/msg/String", latched=True)
w.write("/design", b"\\x00\\x01\\x00\\x00\\x03\\x00\\x00\\x00{}\\x00", 0, 0)
for k in range(2000):
    t = k * 1_000_000
    w.write("/relative_displacement", cdr.encode_joint_state(t, ["main_mass", "tmd"], [k, 0.0]), t, t // 2)
    if k == 1200:
        w.flush()
    if k == 1250:
        os.kill(os.getpid(), 9)  # 49 messages in the chunk in memory are lost
"""


@pytest.fixture
def killed_bag(tmp_path):
    bag = tmp_path / "killed"
    r = subprocess.run([sys.executable, "-c", KILLED_SPLIT_WRITER, str(bag)], cwd=ROOT, timeout=60)
    assert r.returncode == -9
    assert sorted(os.listdir(bag)) == ["killed_0.mcap", "killed_1.mcap", "killed_2.mcap"]
    return bag


def test_reindex_writes_the_metadata_of_the_recoverable_part(killed_bag):
    from rosbags.highlevel import AnyReader, AnyReaderError

    with pytest.raises((AnyReaderError, FileNotFoundError)):  # no metadata.yaml: rosbags refuses the directory
        AnyReader([Path(killed_bag)]).open()
    r = subprocess.run([executable("tmd-reindex"), str(killed_bag)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "killed_2.mcap: 199 messages (cut short" in r.stdout and "--rewrite" in r.stdout
    meta = yaml.safe_load(open(killed_bag / "metadata.yaml"))["rosbag2_bagfile_information"]
    assert meta["relative_file_paths"] == ["killed_0.mcap", "killed_1.mcap", "killed_2.mcap"]
    # file 0: the design and samples 0..500 (0.5 s after the first message is not yet "more than" 0.5 s);
    # file 1: 501..1001; file 2: 1002..1200, flushed right after sample 1200
    assert [f["message_count"] for f in meta["files"]] == [502, 501, 199]
    assert meta["files"][2]["starting_time"]["nanoseconds_since_epoch"] == 1_002_000_000
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]} == \
        {"/design": 1, "/relative_displacement": 1201}
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"][0]["durability"]
           for t in meta["topics_with_message_count"]}
    assert qos == {"/design": "transient_local", "/relative_displacement": "volatile"}
    assert all(t["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
               for t in meta["topics_with_message_count"])
    data = read_bag(str(killed_bag))
    assert not data.complete and len(data.messages["/relative_displacement"]) == 1201


def test_reindex_rewrite_makes_the_bag_open_in_rosbags_with_the_same_messages(killed_bag):
    from rosbags.highlevel import AnyReader

    before = read_bag(str(killed_bag))
    r = subprocess.run([executable("tmd-reindex"), "--rewrite", str(killed_bag)], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert "rewrote killed_2.mcap with a summary: 199 messages" in r.stdout
    after = read_bag(str(killed_bag))
    assert after.complete and after.messages == before.messages  # log time, publish time and bytes
    with AnyReader([Path(killed_bag)]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == {"/design": 1, "/relative_displacement": 1201}
        got = [(t, reader.deserialize(raw, c.msgtype).position[0]) for c, t, raw in reader.messages()
               if c.topic == "/relative_displacement"]
    assert got == [(k * 1_000_000, float(k)) for k in range(1201)]
    assert sorted(os.listdir(killed_bag)) == ["killed_0.mcap", "killed_1.mcap", "killed_2.mcap", "metadata.yaml"]


def test_reindex_of_something_else_is_a_clear_error(tmp_path):
    r = subprocess.run([executable("tmd-reindex"), str(tmp_path / "nothing")], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 1 and "is not a bag directory" in r.stderr and "Traceback" not in r.stderr
    (tmp_path / "empty").mkdir()
    r = subprocess.run([executable("tmd-reindex"), str(tmp_path / "empty")], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 1 and "no NAME_<n>.mcap" in r.stderr
