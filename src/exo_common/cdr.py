"""sensor_msgs/JointState and std_msgs/Float64MultiArray as CDR bytes, and
trajectory_msgs/JointTrajectory read from them, without building rclpy message objects.

The 1 kHz path publishes and takes /joint_states and /joint_command (or, with
``command_interface: forward_effort``, /effort_controller/commands) serialized
(rclpy ``publish(bytes)`` and ``raw=True`` subscriptions): converting a
JointState between Python and C costs more than the control law itself.
This codec writes and reads the standard XCDR1 little-endian encoding that
rmw_fastrtps uses, so the bytes are interchangeable with any ROS 2 node
(tests compare them with rclpy's own serialize_message).

Layout: 4-byte encapsulation header, then, aligned relative to the payload,
Header (int32 sec, uint32 nanosec, string frame_id), string[] name,
float64[] position, velocity, effort. A string is uint32 length (with the
terminating NUL) + bytes + NUL; a sequence is uint32 count + elements, doubles
8-byte aligned. A JointTrajectory is Header, string[] joint_names, then a sequence of
points, each float64[] positions, velocities, accelerations, effort and a
builtin_interfaces/Duration (int32 sec, uint32 nanosec) time_from_start. A
Float64MultiArray is MultiArrayLayout (a sequence of dimensions, each string label,
uint32 size, uint32 stride; uint32 data_offset), then float64[] data.

/exo/reference comes in chunks of hundreds of points: rclpy's deserialisation of one
took 5 ms, in the thread that answers the 1 kHz states, where this reader takes a tenth
of that (:func:`decode_joint_trajectory`).
"""
from __future__ import annotations

import functools
import struct
from typing import NamedTuple

from .errors import ExoError

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


class CdrError(ExoError, ValueError):
    """Bytes that are not a little-endian CDR JointState."""


@functools.lru_cache(maxsize=16)
def _doubles_struct(count: int) -> struct.Struct:
    """Compiled once per array length (2 on the 1 kHz path)."""
    return struct.Struct(f"<{count}d")


def _pad(length: int, alignment: int) -> int:
    return (-length) % alignment


def _string(buf: bytearray, text: bytes) -> None:
    buf += b"\x00" * _pad(len(buf) - 4, 4)
    buf += _U32.pack(len(text) + 1)
    buf += text
    buf += b"\x00"


def leading_stamp_ns(data: bytes) -> int | None:
    """The leading builtin_interfaces/Time of a CDR message (a header's stamp, a Clock's
    time), in nanoseconds; None when the bytes are too short, not little-endian CDR, or
    hold no valid time at or after zero (a bag's log time cannot be negative)."""
    if len(data) < 4 + _STAMP.size or data[1] != 1:
        return None
    sec, nanosec = _STAMP.unpack_from(data, 4)
    if sec < 0 or nanosec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nanosec


def encode_string(text: str) -> bytes:
    """std_msgs/msg/String CDR bytes (what a publisher of ``text`` sends)."""
    buf = bytearray(_ENCAPSULATION)
    _string(buf, text.encode())
    return bytes(buf)


def _doubles(buf: bytearray, values) -> None:
    buf += b"\x00" * _pad(len(buf) - 4, 4)
    buf += _U32.pack(len(values))
    if values:
        buf += b"\x00" * _pad(len(buf) - 4, 8)
        buf += _doubles_struct(len(values)).pack(*values)


def _u32s(buf: bytearray, *values: int) -> None:
    buf += b"\x00" * _pad(len(buf) - 4, 4)
    for value in values:
        buf += _U32.pack(value)


class JointStateEncoder:
    """Encodes JointStates with fixed joint names; the prefix is built once."""

    def __init__(self, names=("hip", "knee"), frame_id: str = ""):
        prefix = bytearray(_ENCAPSULATION)
        prefix += b"\x00" * 8  # stamp, filled per message
        _string(prefix, frame_id.encode())
        prefix += b"\x00" * _pad(len(prefix) - 4, 4)
        prefix += _U32.pack(len(names))
        for name in names:
            _string(prefix, name.encode())
        self._prefix = bytes(prefix)

    def encode(self, sec: int, nanosec: int, position=(), velocity=(), effort=()) -> bytes:
        buf = bytearray(self._prefix)
        _STAMP.pack_into(buf, 4, sec, nanosec)
        _doubles(buf, position)
        _doubles(buf, velocity)
        _doubles(buf, effort)
        return bytes(buf)


def decode_joint_state(data: bytes):
    """(sec, nanosec, names, position, velocity, effort) from CDR bytes.

    Raises CdrError for anything that is not a well-formed little-endian
    JointState (wrong encapsulation, truncated, lengths past the end).
    """
    if len(data) < 16 or data[0:2] != b"\x00\x01":
        raise CdrError("not little-endian CDR")
    try:
        sec, nanosec = _STAMP.unpack_from(data, 4)
        offset = 12
        (length,) = _U32.unpack_from(data, offset)
        offset += 4 + length
        offset += _pad(offset - 4, 4)
        (count,) = _U32.unpack_from(data, offset)
        offset += 4
        if count > len(data):
            raise CdrError("name count past the end")
        names = []
        for _ in range(count):
            offset += _pad(offset - 4, 4)
            (length,) = _U32.unpack_from(data, offset)
            offset += 4
            if length == 0 or offset + length > len(data):
                raise CdrError("string past the end")
            names.append(data[offset:offset + length - 1].decode())
            offset += length
        arrays = []
        for _ in range(3):
            offset += _pad(offset - 4, 4)
            (count,) = _U32.unpack_from(data, offset)
            offset += 4
            if count:
                offset += _pad(offset - 4, 8)
                if offset + 8 * count > len(data):
                    raise CdrError("array past the end")
                arrays.append(_doubles_struct(count).unpack_from(data, offset))
                offset += 8 * count
            else:
                arrays.append(())
    except struct.error as err:
        raise CdrError(f"truncated: {err}") from None
    except UnicodeDecodeError:
        raise CdrError("joint name is not UTF-8") from None
    return sec, nanosec, names, arrays[0], arrays[1], arrays[2]


# std_msgs/Float64MultiArray as the forward_effort command (docs/ros2_control.md): data in
# joint order, as ros2_controllers' JointGroupEffortController takes it (it reads data alone).
# The layout says what the data is: dimension 0 labelled with the joint names (size and
# stride = the joints), and a trailing dimension of size 1 labelled "stamp_ns=N", the sample
# time (ns) the command answers, which the lockstep handshake needs; data_offset stays 0.
# A (joints x 1) array is the same data as a vector, so the layout stays true.
STAMP_LABEL = "stamp_ns="


class EffortCommandEncoder:
    """Encodes Float64MultiArray effort commands for fixed joints, stamped in the layout."""

    def __init__(self, names=("hip", "knee")):
        prefix = bytearray(_ENCAPSULATION)
        prefix += _U32.pack(2)  # two dimensions
        _string(prefix, ",".join(names).encode())
        _u32s(prefix, len(names), len(names))  # size, stride
        self._prefix = bytes(prefix)
        self._size = len(names)

    def encode(self, sec: int, nanosec: int, effort) -> bytes:
        """The command for the sample at sec + nanosec; ``effort`` in joint order."""
        buf = bytearray(self._prefix)
        _string(buf, f"{STAMP_LABEL}{sec * 1_000_000_000 + nanosec}".encode())
        _u32s(buf, 1, 1, 0)  # size, stride; data_offset
        _doubles(buf, effort)
        return bytes(buf)


def decode_float64_multi_array(data: bytes) -> tuple[list, int, tuple]:
    """([(label, size, stride), ...], data_offset, data) of CDR Float64MultiArray bytes;
    CdrError for anything else (wrong encapsulation, truncated, lengths past the end)."""
    try:
        reader = _Reader(data)
        dims = [(reader.string(), reader.u32(), reader.u32()) for _ in range(reader.count(12))]
        return dims, reader.u32(), reader.doubles()
    except struct.error as err:
        raise CdrError(f"truncated: {err}") from None
    except UnicodeDecodeError:
        raise CdrError("dimension label is not UTF-8") from None


_STAMP_DIGITS = len(str(2 ** 63 - 1))


def decode_effort_command(data: bytes) -> tuple[int | None, tuple]:
    """(stamp in ns or None, data) of a Float64MultiArray effort command: the stamp of the
    layout's last dimension when it is labelled "stamp_ns=N" (N decimal digits), else None
    (a command from a publisher that does not stamp: ``ros2 topic pub``, a teleop).

    Raises CdrError for a stamp past a bag's int64 nanoseconds (a longer label is anyone's
    to send, and int() of thousands of digits raises ValueError)."""
    dims, _offset, values = decode_float64_multi_array(data)
    if dims:
        label = dims[-1][0]
        digits = label[len(STAMP_LABEL):]
        if label.startswith(STAMP_LABEL) and digits.isascii() and digits.isdigit():
            if len(digits) > _STAMP_DIGITS or int(digits) >= 2 ** 63:
                raise CdrError(f"stamp_ns past 2^63 - 1 ns: {digits[:24]}...")
            return int(digits), values
    return None, values


def effort_stamp_ns(data: bytes) -> int | None:
    """The stamp of a forward_effort command, in nanoseconds; None when it has none or
    the bytes are no Float64MultiArray (as :func:`leading_stamp_ns`)."""
    try:
        return decode_effort_command(data)[0]
    except CdrError:
        return None


class Time(NamedTuple):
    """builtin_interfaces/Time or Duration."""
    sec: int
    nanosec: int


class Header(NamedTuple):
    stamp: Time
    frame_id: str


class TrajectoryPoint(NamedTuple):
    positions: tuple
    velocities: tuple
    accelerations: tuple
    effort: tuple
    time_from_start: Time


class JointTrajectory(NamedTuple):
    """What :func:`decode_joint_trajectory` reads: the fields of
    trajectory_msgs/JointTrajectory, by the same names."""
    header: Header
    joint_names: list
    points: list


class _Reader:
    """A cursor over CDR bytes; every read checks the end (CdrError past it)."""

    def __init__(self, data: bytes):
        if len(data) < 12 or data[0:2] != b"\x00\x01":
            raise CdrError("not little-endian CDR")
        self.data = data
        self.offset = 4

    def _align(self, alignment: int) -> None:
        self.offset += _pad(self.offset - 4, alignment)

    def u32(self) -> int:
        self._align(4)
        (value,) = _U32.unpack_from(self.data, self.offset)
        self.offset += 4
        return value

    def time(self) -> Time:
        self._align(4)
        value = Time(*_STAMP.unpack_from(self.data, self.offset))
        self.offset += 8
        return value

    def string(self) -> str:
        length = self.u32()
        if length == 0 or self.offset + length > len(self.data):
            raise CdrError("string past the end")
        text = self.data[self.offset:self.offset + length - 1].decode()
        self.offset += length
        return text

    def doubles(self) -> tuple:
        count = self.u32()
        if not count:
            return ()
        self._align(8)
        if self.offset + 8 * count > len(self.data):
            raise CdrError("array past the end")
        values = _doubles_struct(count).unpack_from(self.data, self.offset)
        self.offset += 8 * count
        return values

    def count(self, smallest_element: int) -> int:
        """A sequence's length, refused if its elements could not fit in what is left."""
        count = self.u32()
        if count * smallest_element > len(self.data) - self.offset:
            raise CdrError("sequence past the end")
        return count


def decode_trajectory_head(data: bytes) -> tuple[Header, list[str], int, int]:
    """(header, joint_names, number of points, offset of the first point) of CDR
    JointTrajectory bytes; CdrError as :func:`decode_joint_trajectory`."""
    try:
        reader = _Reader(data)
        header = Header(reader.time(), reader.string())
        names = [reader.string() for _ in range(reader.count(5))]
        count = reader.count(24)  # an empty point: four counts and a Duration
        return header, names, count, reader.offset
    except struct.error as err:
        raise CdrError(f"truncated: {err}") from None
    except UnicodeDecodeError:
        raise CdrError("joint name is not UTF-8") from None


def decode_joint_trajectory(data: bytes) -> JointTrajectory:
    """A trajectory_msgs/JointTrajectory from CDR bytes (the fields, as named tuples).

    Raises CdrError for anything that is not a well-formed little-endian
    JointTrajectory (wrong encapsulation, truncated, lengths past the end)."""
    header, names, count, offset = decode_trajectory_head(data)
    reader = _Reader(data)
    reader.offset = offset
    points = []
    doubles, time = reader.doubles, reader.time
    try:
        for _ in range(count):
            points.append(TrajectoryPoint(doubles(), doubles(), doubles(), doubles(), time()))
    except struct.error as err:
        raise CdrError(f"truncated: {err}") from None
    return JointTrajectory(header, names, points)


_TRANSFORM = struct.Struct("<7d")  # translation x, y, z; rotation x, y, z, w


def encode_tf_message(sec: int, nanosec: int, transforms) -> bytes:
    """tf2_msgs/msg/TFMessage CDR bytes: each transform (``parent``, ``child``,
    ``translation``, ``rotation``, as exo_plant.kinematics.Transform) stamped (sec,
    nanosec). The wheels have no tf2_msgs Python package, and a bag or a viewer takes the
    bytes as they are."""
    buf = bytearray(_ENCAPSULATION)
    buf += _U32.pack(len(transforms))
    for parent, child, translation, rotation in transforms:
        buf += b"\x00" * _pad(len(buf) - 4, 4)
        buf += _STAMP.pack(sec, nanosec)
        _string(buf, parent.encode())
        _string(buf, child.encode())
        buf += b"\x00" * _pad(len(buf) - 4, 8)
        buf += _TRANSFORM.pack(*translation, *rotation)
    return bytes(buf)
