"""Record topics into a rosbag2 bag (metadata version 9, MCAP storage) with rosbags.

Subscriptions are raw (serialized CDR, nothing decoded) and live on a node that
no executor spins: :meth:`BagRecorder.drain`, called from the orchestrator's
loop, takes every queued message at once, so recording costs one call per loop
instead of one executor round per message. Each message is stamped with its own header
stamp (sample time in lockstep): every recorded type starts with a
builtin_interfaces/Time (a Header's stamp, or /clock's clock), but the forward_effort
commands (std_msgs/Float64MultiArray on the effort topic, recorded in place of
/joint_command), whose stamp is in their layout (exo_common.cdr.decode_effort_command).

The bag also holds the leg, so that a viewer (Foxglove) draws it moving: the run's URDF as
/robot_description (std_msgs/String, offered transient local, at time 0), and the frames
of each /joint_states sample as /tf (tf2_msgs/msg/TFMessage: pelvis -> thigh -> shank ->
foot, exo_plant.kinematics), stamped with that sample.
"""
from __future__ import annotations

import functools
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from exo_common import rclpy_private
from exo_common.cdr import (
    effort_stamp_ns,
    encode_string,
    leading_stamp_ns,
)
from exo_common.guard import MessageGuard
from exo_common.ros import (
    CLOCK_QOS,
    COMMAND_QOS,
    EFFORT_COMMAND_QOS,
    REFERENCE_QOS,
    REPORT_QOS,
    STATE_QOS,
)
from exo_plant.kinematics import tf_message

# Each topic's QoS, with a history of 20 s at 1 kHz: the recorder drains from the
# orchestrator's loop, which two busy cores can hold up for a moment.
_DEPTH = 20_000
# drained in this order: /exo/reference before /joint_states, so that the live view (tap)
# has a sample's reference chunk when the sample arrives in the same drain
TOPICS = (
    ("/exo/reference", JointTrajectory, "trajectory_msgs/msg/JointTrajectory", REFERENCE_QOS),
    ("/joint_states", JointState, "sensor_msgs/msg/JointState", STATE_QOS),
    ("/joint_command", JointState, "sensor_msgs/msg/JointState", COMMAND_QOS),
    ("/exo/metrics", DiagnosticArray, "diagnostic_msgs/msg/DiagnosticArray", REPORT_QOS),
    ("/clock", Clock, "rosgraph_msgs/msg/Clock", CLOCK_QOS),
    ("/exo/eso", JointState, "sensor_msgs/msg/JointState", COMMAND_QOS),  # when published
)
PER_SAMPLE_TOPICS = ("/joint_states", "/joint_command", "/exo/eso")  # one message per sample
OPTIONAL_TOPICS = ("/exo/metrics", "/exo/eso")  # the run may start before they have data
DERIVED_TOPICS = ("/robot_description", "/tf")  # written by the recorder itself
_DESCRIPTION_QOS = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE,
                       QosDurability.TRANSIENT_LOCAL, QosTime(0, 0), QosTime(0, 0),
                       QosLiveliness.AUTOMATIC, QosTime(0, 0), False)


class _Channel:
    """One recorded topic: its raw subscription, its connection in the bag, its counts."""

    def __init__(self, topic: str, subscription, connection, write, samples: int,
                 dt_ns: int, then=None, per_sample: bool = False, stamp=leading_stamp_ns):
        self.topic = topic
        self._stamp = stamp
        self.subscription = subscription
        self.connection = connection
        self._write = write
        self._then = then  # called with (stamp, data) after each message is written
        self._dt_ns = dt_ns
        self.count = 0
        self.unstamped = 0  # messages without a readable stamp
        self.last_stamp = 0
        # per-sample topics: which of the run's samples 0..samples-1 the bag holds (a resent
        # sample, one out of order and the plant's sample after the run count once or not)
        self._seen = bytearray(samples if per_sample else 0)
        self.samples = 0

    def write(self, data: bytes) -> None:
        stamp = self._stamp(data)
        if stamp is None:
            # the bag records what was published, also a malformed message (a faulty
            # node's): at the topic's last stamp, and counted
            stamp = self.last_stamp
            self.unstamped += 1
        else:
            index, off_grid = divmod(stamp, self._dt_ns)
            if not off_grid and index < len(self._seen) and not self._seen[index]:
                self._seen[index] = 1
                self.samples += 1
        self.last_stamp = stamp
        self._write(self.connection, stamp, data)
        self.count += 1
        if self._then is not None:
            self._then(stamp, data)


class BagRecorder:
    """Raw subscriptions on ``node`` (not spun) written to a bag at ``path``; the run has
    ``samples`` samples, ``dt_ns`` apart, on a leg with the URDF ``robot_description`` and
    link lengths ``leg_lengths`` (L1, L2, m). With ``forward_effort_topic`` the commands
    are recorded from there (command_interface: forward_effort) instead of /joint_command.
    ``tap(topic, data)``, when given, gets every message recorded too (the live view, which
    then needs no subscriptions of its own for these topics)."""

    def __init__(self, node, path: Path, custom_data: dict[str, str], samples: int,
                 dt_ns: int, robot_description: str, leg_lengths: tuple[float, float],
                 forward_effort_topic: str | None = None, tap=None):
        if path.exists():
            raise FileExistsError(f"--bag {path}: already exists; choose a new directory")
        rclpy_private.implementation()  # drain() takes through rclpy's private API
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.node = node
        typestore = get_typestore(Stores.ROS2_JAZZY)
        self.writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        for key, value in custom_data.items():
            self.writer.set_custom_data(key, value)
        self.writer.open()
        description = self.writer.add_connection(
            "/robot_description", "std_msgs/msg/String", typestore=typestore,
            offered_qos_profiles=[_DESCRIPTION_QOS])
        self.writer.write(description, 0, encode_string(robot_description))
        self._tf = self.writer.add_connection("/tf", "tf2_msgs/msg/TFMessage",
                                              typestore=typestore)
        self._leg_lengths = leg_lengths
        self._frames_guard = MessageGuard(dt_ns, need_position=True, need_effort=False)
        self._derived = dict.fromkeys(DERIVED_TOPICS, 0)
        self._derived["/robot_description"] = 1
        self._channels = []
        topics = TOPICS
        self.per_sample_topics = PER_SAMPLE_TOPICS
        if forward_effort_topic is not None:
            # volatile, as the plant listens: a volatile writer (ros2 topic pub) matches a
            # volatile reader only, and what the plant applies must be in the bag
            effort = (forward_effort_topic, Float64MultiArray, "std_msgs/msg/Float64MultiArray",
                      EFFORT_COMMAND_QOS)
            topics = tuple(effort if row[0] == "/joint_command" else row for row in TOPICS)
            self.per_sample_topics = tuple(forward_effort_topic if t == "/joint_command" else t
                                           for t in PER_SAMPLE_TOPICS)
        for topic, msg_type, type_name, qos in topics:
            connection = self.writer.add_connection(topic, type_name, typestore=typestore)
            deep = QoSProfile(depth=_DEPTH, reliability=qos.reliability,
                              durability=qos.durability)
            subscription = node.create_subscription(msg_type, topic, _unused, deep, raw=True)
            then = self._write_frames if topic == "/joint_states" else None
            self._channels.append(_Channel(
                topic, subscription, connection, self.writer.write, samples, dt_ns, then,
                topic in self.per_sample_topics,
                effort_stamp_ns if topic == forward_effort_topic else leading_stamp_ns))
        self._deliveries = [
            (c.subscription, c.write if tap is None else functools.partial(
                _write_and_tap, c.write, tap, c.topic)) for c in self._channels]

    @property
    def topics(self) -> list[str]:
        """The topics recorded from subscriptions."""
        return [channel.topic for channel in self._channels]

    def _write_frames(self, stamp: int, data: bytes) -> None:
        """/tf for the /joint_states sample ``data`` (stamped ``stamp``), its joints matched
        by name; none for a sample the plant's guard would refuse (anyone on the domain may
        publish one: the bag has it on /joint_states)."""
        sample = self._frames_guard.read(data)
        if sample is None:
            return
        _index, (q1, q2), _velocity, _effort = sample
        self.writer.write(self._tf, stamp, tf_message(*self._leg_lengths, stamp, q1, q2))
        self._derived["/tf"] += 1

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic, the recorder's own (DERIVED_TOPICS) included."""
        return {**{channel.topic: channel.count for channel in self._channels},
                **self._derived}

    @property
    def samples(self) -> dict[str, int]:
        """Samples of the run recorded per per-sample topic, each once."""
        return {channel.topic: channel.samples for channel in self._channels
                if channel.topic in self.per_sample_topics}

    @property
    def unstamped(self) -> dict[str, int]:
        """Messages written per topic without a readable stamp."""
        return {channel.topic: channel.unstamped for channel in self._channels}

    def matched(self) -> dict[str, int]:
        """Publishers matched per topic."""
        return {channel.topic: channel.subscription.get_publisher_count()
                for channel in self._channels}

    def drain(self) -> int:
        """Write every message waiting; return how many."""
        written = 0
        for subscription, deliver in self._deliveries:
            written += rclpy_private.take_all(subscription, deliver)
        return written

    def complete(self, samples: int) -> bool:
        """Every sample of the run, its command and its observer state recorded."""
        recorded = self.samples
        return all(recorded[topic] >= samples for topic in self.per_sample_topics)

    def close(self) -> None:
        """Write what is waiting, close the bag, and destroy the subscriptions' node: the
        run's context can then end its DDS participant (a node left to the garbage
        collector kept it, and its threads, alive past the run: exo paper slowed down run
        after run)."""
        self.drain()
        self.writer.close()
        self.node.destroy_node()


def _write_and_tap(write, tap, topic: str, data: bytes) -> None:
    write(data)
    tap(topic, data)


def _unused(_msg) -> None:
    """Subscriptions need a callback; this node is never spun, so it never runs."""
