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


def test_bulk_joint_state_columns_equal_the_per_message_decoder():
    # one layout decoded as an array, others one by one: the numbers are the per-message ones
    msgs = [cdr.encode_joint_state(k * 1_000_000 + 7, ["main_mass", "tmd"], [0.1 * k, -k], [k / 3, 2.0])
            for k in range(50)]
    msgs += [cdr.encode_joint_state(99, ["tmd", "main_mass"], [1.0, 2.0], [3.0, 4.0]),  # other order
             cdr.encode_joint_state(98, ["main_mass"], [5.0], []),  # a joint missing, no velocity
             cdr.encode_joint_state(97, ["main_mass", "tmd"], [6.0], [7.0, 8.0]),  # position too short
             cdr.encode_joint_state(96, ["main_mass", "tmd"], [1.5, 2.5], [3.5, 4.5], frame_id="abcd"),
             cdr.encode_joint_state(95, ["main_mass", "tmd"], [9.0, 8.0], [7.0, 6.0]) + b"\0\0\0\0"]  # padded
    stamps, (pos, vel) = cdr.joint_state_columns(msgs, [("position", ("main_mass", "tmd")),
                                                        ("velocity", ("main_mass", "tmd"))])
    for i, b in enumerate(msgs):
        d = cdr.decode_joint_state(b)
        assert stamps[i] == d.stamp_ns
        for values, field in ((pos, d.position), (vel, d.velocity)):
            want = [field[d.name.index(j)] if j in d.name and len(field) == len(d.name) else math.nan
                    for j in ("main_mass", "tmd")]
            assert [v if v == v else "nan" for v in values[i]] == [v if v == v else "nan" for v in want]


def test_bulk_wrench_columns_equal_the_per_message_decoder():
    msgs = [cdr.encode_wrench_stamped(k, (k * 0.5, -1.0, 2.0), (0.0, 1e-9, k), "main_mass") for k in range(20)]
    msgs.append(cdr.encode_wrench_stamped(5, (1.0, 2.0, 3.0), frame_id="other_frame"))
    stamps, values = cdr.wrench_stamped_columns(msgs)
    for i, b in enumerate(msgs):
        s, _, f, t = cdr.decode_wrench_stamped(b)
        assert stamps[i] == s and tuple(values[i]) == (*f, *t)


def test_bulk_decode_of_a_malformed_message_is_a_cdr_error():
    good = cdr.encode_joint_state(1, ["main_mass", "tmd"], [0.0, 0.0])
    with pytest.raises(cdr.CdrError):
        cdr.joint_state_columns([good, good[:-9] + b"\xff" * 9], [("position", ("main_mass",))])


def test_clock_matches_rclpy():
    from rosgraph_msgs.msg import Clock

    m = deserialize_message(cdr.encode_clock(1_797_000_123_456_789_012), Clock)
    assert (m.clock.sec, m.clock.nanosec) == (1_797_000_123, 456_789_012)


def test_joint_state_reader_equals_the_decoder_across_layouts():
    r = cdr.JointStateReader()
    msgs = [cdr.encode_joint_state(k, ["main_mass", "tmd"], [k * 0.1, -1.0]) for k in range(5)]
    msgs += [cdr.encode_joint_state(9, ["main_mass", "tmd"], [], [1.0, 2.0]),  # another layout
             cdr.encode_joint_state(10, ["tmd", "main_mass"], [3.0, 4.0]),  # same length, names swapped
             cdr.encode_joint_state(11, ["main_mass", "tmd"], [5.0, 6.0], frame_id="a"),
             cdr.encode_joint_state(12, ["main_mass", "tmd"], [7.0, 8.0], frame_id="b"),  # frame differs
             cdr.encode_joint_state(13, ["main_mass", "tmd"], [7.5, 8.5]) + b"\0\0\0\0"]  # padding
    for b in msgs + msgs:
        assert r.read(b) == cdr.decode_joint_state(b)
