"""The JointState codec against rclpy's own serialisation."""
import math
import struct

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from exo_common.cdr import CdrError, JointStateEncoder, decode_joint_state, leading_stamp_ns


def _message(names, position, velocity, effort, sec=12, nanosec=345_000_000, frame=""):
    msg = JointState(name=list(names), position=list(position), velocity=list(velocity),
                     effort=list(effort))
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = sec, nanosec, frame
    return msg


@pytest.mark.parametrize("position, velocity, effort", [
    ((0.1, -0.2), (1.5, 2.5), (30.0, -4.0)),   # a plant sample
    ((), (), (12.5, -3.25)),                     # a command
    ((math.pi,), (), ()),
])
@pytest.mark.parametrize("names, frame", [(("hip", "knee"), ""), (("a", "bcdefgh", "i"), "leg")])
def test_encoding_matches_rclpy_serialization(names, frame, position, velocity, effort):
    """Same layout. rclpy's buffer leaves padding (and 8 trailing bytes) uninitialised,
    so the comparison is field by field through both decoders, not byte by byte."""
    ours = JointStateEncoder(names, frame).encode(12, 345_000_000, position, velocity, effort)
    theirs = serialize_message(_message(names, position, velocity, effort, frame=frame))
    assert decode_joint_state(ours) == decode_joint_state(theirs)
    msg = deserialize_message(ours, JointState)
    assert (list(msg.name), msg.header.frame_id, tuple(msg.position), tuple(msg.velocity),
            tuple(msg.effort)) == (list(names), frame, position, velocity, effort)


def test_rclpy_reads_what_we_write():
    data = JointStateEncoder().encode(7, 8, (0.5, 0.25), (), (1.0, 2.0))
    msg = deserialize_message(data, JointState)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (7, 8)
    assert list(msg.name) == ["hip", "knee"] and list(msg.effort) == [1.0, 2.0]


def test_decoding_reads_what_rclpy_writes():
    data = serialize_message(_message(("hip", "knee"), (0.1, 0.2), (0.3, 0.4), (5.0, 6.0)))
    assert decode_joint_state(data) == (12, 345_000_000, ["hip", "knee"], (0.1, 0.2), (0.3, 0.4),
                                        (5.0, 6.0))


@pytest.mark.parametrize("data", [b"", b"\x01\x00\x00\x00" + b"\x00" * 40,
                                  JointStateEncoder().encode(1, 2, (1.0, 2.0))[:-5]])
def test_malformed_bytes_raise_cdr_error(data):
    with pytest.raises(CdrError):
        decode_joint_state(data)


@pytest.mark.parametrize("sec, nanosec, expected", [
    (2, 5, 2_000_000_005), (-1, 0, None), (0, 1_000_000_000, None)])
def test_the_recorder_takes_a_log_time_only_from_a_valid_stamp(sec, nanosec, expected):
    data = JointStateEncoder().encode(0, 0, effort=(1.0, 2.0))
    data = data[:4] + struct.pack("<iI", sec, nanosec) + data[12:]
    assert leading_stamp_ns(data) == expected


def test_the_recorder_takes_no_log_time_from_bytes_too_short_for_a_stamp():
    assert leading_stamp_ns(b"\x00\x01\x00\x00junk") is None


def test_a_joint_trajectory_decodes_as_rclpy_serialized_it():
    from builtin_interfaces.msg import Duration
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from exo_common.cdr import decode_joint_trajectory

    msg = JointTrajectory(joint_names=["hip", "knee", "ankle"])
    msg.header.frame_id = "leg"
    msg.header.stamp.sec, msg.header.stamp.nanosec = 3, 250
    msg.points = [JointTrajectoryPoint(positions=[1.5, -2.0, 0.125], velocities=[],
                                       accelerations=[4.0], effort=[0.5, 0.25],
                                       time_from_start=Duration(sec=1, nanosec=9))]
    decoded = decode_joint_trajectory(serialize_message(msg))
    assert decoded.header.stamp == (3, 250) and decoded.header.frame_id == "leg"
    assert decoded.joint_names == ["hip", "knee", "ankle"]
    (point,) = decoded.points
    assert point == ((1.5, -2.0, 0.125), (), (4.0,), (0.5, 0.25), (1, 9))


def _tf_message(typestore, sec, nanosec, transforms):
    types = typestore.types

    def stamped(transform):
        (tx, ty, tz), (qx, qy, qz, qw) = transform.translation, transform.rotation
        return types["geometry_msgs/msg/TransformStamped"](
            header=types["std_msgs/msg/Header"](
                stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                frame_id=transform.parent),
            child_frame_id=transform.child,
            transform=types["geometry_msgs/msg/Transform"](
                translation=types["geometry_msgs/msg/Vector3"](x=tx, y=ty, z=tz),
                rotation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)))

    return types["tf2_msgs/msg/TFMessage"](transforms=[stamped(t) for t in transforms])


@pytest.mark.parametrize("parent, child", [("pelvis", "thigh"), ("a", "long_frame_name_x")])
def test_tf_message_is_byte_for_byte_rosbags_serialization(parent, child):
    """The wheels have no tf2_msgs for rclpy; rosbags' own CDR serialiser is the
    independent reference, byte for byte (it zeroes its padding)."""
    from rosbags.typesys import Stores, get_typestore

    from exo_common.cdr import encode_tf_message
    from exo_plant.kinematics import Transform, frame_transforms

    typestore = get_typestore(Stores.ROS2_JAZZY)
    transforms = (*frame_transforms(0.54, 0.48, 0.3, -0.7),
                  Transform(parent, child, (1.0, -2.0, 3.0), (0.5, 0.5, -0.5, 0.5)))
    theirs = typestore.serialize_cdr(_tf_message(typestore, 7, 250_000_000, transforms),
                                     "tf2_msgs/msg/TFMessage")
    assert encode_tf_message(7, 250_000_000, transforms) == bytes(theirs)


def _multi_array(data, dims=(), offset=0):
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    msg = Float64MultiArray(data=list(data))
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride)
                      for label, size, stride in dims]
    msg.layout.data_offset = offset
    return msg


def test_an_effort_command_is_what_rclpy_reads_as_float64_multi_array():
    from std_msgs.msg import Float64MultiArray

    from exo_common.cdr import EffortCommandEncoder, decode_float64_multi_array

    ours = EffortCommandEncoder().encode(12, 345_000_000, (30.5, -4.25))
    msg = deserialize_message(ours, Float64MultiArray)
    assert list(msg.data) == [30.5, -4.25] and msg.layout.data_offset == 0
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [
        ("hip,knee", 2, 2), ("stamp_ns=12345000000", 1, 1)]
    assert decode_float64_multi_array(ours) == decode_float64_multi_array(
        serialize_message(msg))


@pytest.mark.parametrize("dims, offset, data", [
    ((("hip,knee", 2, 2), ("stamp_ns=7000001", 1, 1)), 0, (1.5, -2.0)),
    ((), 0, (1.0, 2.0)),                         # ros2 topic pub's: no layout
    ((("x", 3, 3),), 5, (1.0, 2.0, 3.0)),
    ((("rows", 0, 0),), 0, ()),
])
def test_a_float64_multi_array_decodes_as_rclpy_serialized_it(dims, offset, data):
    from exo_common.cdr import decode_float64_multi_array

    assert decode_float64_multi_array(serialize_message(_multi_array(data, dims, offset))) == (
        [tuple(d) for d in dims], offset, data)


@pytest.mark.parametrize("dims, stamp", [
    ((("hip,knee", 2, 2), ("stamp_ns=7000001", 1, 1)), 7_000_001),
    ((), None), ((("hip,knee", 2, 2),), None), ((("stamp_ns=-5", 1, 1),), None),
    ((("stamp_ns=", 1, 1),), None), ((("stamp_ns=12a", 1, 1),), None),
])
def test_an_effort_commands_stamp_is_read_from_the_layout_only_when_written_so(dims, stamp):
    from exo_common.cdr import decode_effort_command

    assert decode_effort_command(serialize_message(_multi_array((1.0, 2.0), dims))) == (
        stamp, (1.0, 2.0))


@pytest.mark.parametrize("digits", ["9" * 20, "1" * 5000, str(2 ** 63)])
def test_an_effort_stamp_past_a_bags_int64_nanoseconds_raises_cdr_error(digits):
    from exo_common.cdr import decode_effort_command

    data = serialize_message(_multi_array((1.0, 2.0), (("hip,knee", 2, 2),
                                                       (f"stamp_ns={digits}", 1, 1))))
    with pytest.raises(CdrError, match="past 2\\^63"):
        decode_effort_command(data)
    assert decode_effort_command(serialize_message(_multi_array(
        (1.0, 2.0), ((f"stamp_ns={2 ** 63 - 1}", 1, 1),))))[0] == 2 ** 63 - 1


@pytest.mark.parametrize("data", [b"", b"\x01\x00\x00\x00" + b"\x00" * 16,
                                  b"\x00\x01\x00\x00\xff\xff\xff\x00" + b"\x00" * 8])
def test_malformed_float64_multi_array_bytes_raise_cdr_error(data):
    from exo_common.cdr import EffortCommandEncoder, decode_float64_multi_array

    with pytest.raises(CdrError):
        decode_float64_multi_array(data)
    with pytest.raises(CdrError):
        decode_float64_multi_array(EffortCommandEncoder().encode(1, 2, (1.0, 2.0))[:-3])
