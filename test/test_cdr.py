"""CDR codecs against rclpy's own (de)serialisation (the reference implementation)."""
import math

import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from tmd_control.recording import cdr


@pytest.mark.parametrize("names, pos, vel, eff, frame", [
    (["main_mass", "tmd"], [0.1, -2.5], [], [], ""),
    (["main_mass", "tmd"], [], [1e-9, 3.0], [], "x"),
    (["floor", "main_mass", "tmd"], [1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [0.0, -7.5, 0.0], "world"),
    ([], [], [], [], "abc"),
])
def test_joint_state_matches_rclpy(names, pos, vel, eff, frame):
    stamp = 1_797_000_123_456_789_012
    ours = cdr.encode_joint_state(stamp, names, pos, vel, eff, frame)
    m = deserialize_message(ours, JointState)  # rclpy reads our bytes
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == divmod(stamp, 10 ** 9)
    assert m.header.frame_id == frame and list(m.name) == names
    assert list(m.position) == pos and list(m.velocity) == vel and list(m.effort) == eff
    ref = serialize_message(m)
    # rclpy leaves its padding bytes uninitialised and appends a few: same fields, same offsets
    assert len(ref) >= len(ours) and ref[:8] == ours[:8]
    assert cdr.encode_joint_state(*cdr.decode_joint_state(ref)[:1], names, pos, vel, eff, frame) == ours
    d = cdr.decode_joint_state(ref)
    assert d.stamp_ns == stamp and d.name == names and list(d.position) == pos and list(d.effort) == eff


def test_wrench_stamped_matches_rclpy():
    ours = cdr.encode_wrench_stamped(5_000_000_123, (1.5, -2.0, math.pi), frame_id="main_mass")
    m = deserialize_message(ours, WrenchStamped)
    assert m.wrench.force.x == 1.5 and m.wrench.force.z == math.pi and m.header.frame_id == "main_mass"
    assert m.header.stamp.sec == 5 and m.header.stamp.nanosec == 123
    ref = serialize_message(m)
    assert len(ref) >= len(ours)
    stamp, frame, force, torque = cdr.decode_wrench_stamped(ref)
    assert stamp == 5_000_000_123 and force == (1.5, -2.0, math.pi) and torque == (0.0, 0.0, 0.0)
    assert cdr.decode_stamp(ours) == 5_000_000_123


def test_truncated_is_an_error():
    b = cdr.encode_joint_state(1, ["main_mass", "tmd"], [1.0, 2.0])
    with pytest.raises(cdr.CdrError):
        cdr.decode_joint_state(b[:-5])
    with pytest.raises(cdr.CdrError):
        cdr.decode_joint_state(b"\x00\x00\x00\x00" + b[4:])  # big endian: not ours
