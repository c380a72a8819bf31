"""``exo run --foxglove``: the run served live to Foxglove through the Foxglove SDK's
WebSocket server (protocol subprotocol ``foxglove.sdk.v1``), on an ephemeral loopback
port behind :class:`~exo_bringup.ws_guard.FrameGuard`, which holds the public address
and disconnects and counts a client that sends what the protocol does not take.

No rclpy here: the orchestrator's loop hands this every message it takes from its raw
subscriptions (:meth:`LiveView.deliver`, the CDR bytes as the graph carries them), and
the channels log those bytes unchanged (message encoding ``cdr``, schema encoding
``ros2msg``, the definitions rosbags generates). From each /joint_states sample it
derives, while a client subscribes to them, /tf (the leg's frames, exo_plant.kinematics)
and /exo/live/reference and /exo/live/error (sensor_msgs/JointState: the reference at
that sample, and the tracking error yd - y with its rate, for plots against the
measured position). /robot_description (the URDF) is logged again whenever a client
subscribes to it, so a late client still gets it.

Every message is logged at its sample time (a per-sample topic's own stamp, any other
at the latest sample time seen) and the server broadcasts that time (the ``time``
capability): the client's timeline is the run's sample time, in which the /tf stamps
are, in lockstep and in realtime alike.

Parameters: exo_controller's ROS parameters appear to the client as
``exo_controller.<name>`` (``exo_controller.controller_type``,
``exo_controller.pd.kp``, ...). The SDK calls the listener on its own threads and
sends nothing else to that client until it returns, so a get is answered from the
values the orchestrator's loop keeps (read once the controller is up, after each set,
and every second while a client subscribes to parameter updates, to which a change, a
``--switch`` included, is then pushed: the reads cost the controller's process, so
only while someone watches), and
a set is queued (:class:`ParameterRequest`) for the loop to make through the ROS
parameter services (exo_bringup.live_view_ros), where the controller's own validation
applies; the SDK thread waits at most PARAMETER_TIMEOUT_S for it. A refused value goes
back with its reason as a status message (level error), and the reply holds the
parameter's current value.
"""
from __future__ import annotations

import math
import queue
import threading
from dataclasses import dataclass, field

import foxglove
from foxglove.websocket import Capability

from exo_common.cdr import JointStateEncoder, encode_tf_message
from exo_common.errors import UsageError
from exo_common.guard import MessageGuard
from exo_common.stamps import JOINTS
from exo_plant.kinematics import frame_transforms
from exo_trajectory.buffer import MalformedReference, ReferenceBuffer, reference_samples_from_cdr

from .ws_guard import FrameGuard

NODE = "exo_controller"
PREFIX = NODE + "."  # a controller parameter's name as the client sees it
PARAMETER_TIMEOUT_S = 2.0  # an SDK thread waits this long for the loop's answer
# messages queued per client (the SDK drops the oldest beyond): over a second of every
# topic, so a client that falls behind for a moment loses nothing
BACKLOG = 10_000
STOP_TIMEOUT_S = 2.0

# (topic, type) taken from the graph and logged as they are
GRAPH_TOPICS = (
    ("/joint_states", "sensor_msgs/msg/JointState"),
    ("/joint_command", "sensor_msgs/msg/JointState"),
    ("/exo/reference", "trajectory_msgs/msg/JointTrajectory"),
    ("/exo/metrics", "diagnostic_msgs/msg/DiagnosticArray"),
    ("/exo/eso", "sensor_msgs/msg/JointState"),
    ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
    ("/clock", "rosgraph_msgs/msg/Clock"),
)
# (topic, type) this module makes
DERIVED_TOPICS = (
    ("/robot_description", "std_msgs/msg/String"),
    ("/tf", "tf2_msgs/msg/TFMessage"),
    ("/exo/live/reference", "sensor_msgs/msg/JointState"),
    ("/exo/live/error", "sensor_msgs/msg/JointState"),
)
SERVED_TOPICS = tuple(topic for topic, _ in GRAPH_TOPICS + DERIVED_TOPICS)
_STAMPED = {"/joint_states", "/joint_command", "/exo/eso"}  # one message per sample


def schema(type_name: str) -> foxglove.Schema:
    """The ROS 2 message definition of ``type_name`` (with its dependencies, as rosbag2
    and the ROS 2 bridge give them)."""
    from rosbags.typesys import Stores, get_typestore

    text, _digest = get_typestore(Stores.ROS2_JAZZY).generate_msgdef(type_name, ros_version=2)
    return foxglove.Schema(name=type_name, encoding="ros2msg", data=text.encode())


def string_cdr(text: str) -> bytes:
    """std_msgs/msg/String CDR bytes (what a publisher of ``text`` sends)."""
    data = text.encode()
    return b"\x00\x01\x00\x00" + (len(data) + 1).to_bytes(4, "little") + data + b"\x00"


def _stamp_ns(data: bytes) -> int | None:
    """The leading builtin_interfaces/Time of little-endian CDR bytes, or None."""
    if len(data) < 12 or data[1] != 1:
        return None
    sec = int.from_bytes(data[4:8], "little", signed=True)
    nanosec = int.from_bytes(data[8:12], "little")
    if sec < 0 or nanosec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nanosec


# -- parameters: ROS values <-> the client's --------------------------------------------
# rcl_interfaces/msg/ParameterType codes
BOOL, INTEGER, DOUBLE, STRING = 1, 2, 3, 4
BOOL_ARRAY, INTEGER_ARRAY, DOUBLE_ARRAY, STRING_ARRAY = 6, 7, 8, 9
_TYPE_NAMES = {BOOL: "a bool", INTEGER: "an integer", DOUBLE: "a float", STRING: "a string",
               BOOL_ARRAY: "a list of bools", INTEGER_ARRAY: "a list of integers",
               DOUBLE_ARRAY: "a list of floats", STRING_ARRAY: "a list of strings"}


class ParameterRefused(UsageError):
    """A value the client sent that cannot be a value of the parameter's ROS type."""


def to_client(name: str, ros_type: int, value) -> foxglove.Parameter:
    """The client's parameter ``exo_controller.<name>`` for a ROS value of ``ros_type``
    (doubles keep their type when whole: 600.0 stays a float)."""
    if ros_type == DOUBLE:
        return foxglove.Parameter(PREFIX + name, value=float(value),
                                  type=foxglove.ParameterType.Float64)
    if ros_type == DOUBLE_ARRAY:
        return foxglove.Parameter(PREFIX + name, value=[float(v) for v in value],
                                  type=foxglove.ParameterType.Float64Array)
    if ros_type in (BOOL_ARRAY, INTEGER_ARRAY, STRING_ARRAY):
        return foxglove.Parameter(PREFIX + name, value=list(value))
    return foxglove.Parameter(PREFIX + name, value=value)


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def from_client(ros_type: int, value):
    """The Python value for a ROS parameter of ``ros_type`` from the client's ``value``;
    ParameterRefused naming the expected type when it cannot be one (ranges are the
    node's to check)."""
    ok = {BOOL: lambda v: isinstance(v, bool),
          INTEGER: lambda v: isinstance(v, int) and not isinstance(v, bool),
          DOUBLE: lambda v: _number(v) and math.isfinite(v),
          STRING: lambda v: isinstance(v, str)}
    if ros_type in ok:
        if ok[ros_type](value):
            return float(value) if ros_type == DOUBLE else value
    elif ros_type in (BOOL_ARRAY, INTEGER_ARRAY, DOUBLE_ARRAY, STRING_ARRAY):
        element = {BOOL_ARRAY: BOOL, INTEGER_ARRAY: INTEGER, DOUBLE_ARRAY: DOUBLE,
                   STRING_ARRAY: STRING}[ros_type]
        if isinstance(value, list) and all(ok[element](v) for v in value):
            return [float(v) for v in value] if ros_type == DOUBLE_ARRAY else list(value)
    raise ParameterRefused(f"expected {_TYPE_NAMES.get(ros_type, 'a supported type')}, got "
                           f"{value!r}")


@dataclass
class ParameterRequest:
    """A client's set, waiting for the loop's answer: ``names`` are ROS names (no
    prefix), ``values`` the client's values."""

    names: list[str]
    values: list
    done: threading.Event = field(default_factory=threading.Event)


class _Listener:
    """The SDK's callbacks (on its threads): requests go to the loop through a queue, and
    nothing here calls the server (that deadlocks the SDK)."""

    def __init__(self, view: LiveView):
        self.view = view

    def on_subscribe(self, _client, channel) -> None:
        if channel.topic == "/robot_description":
            self.view.description_wanted.set()

    def on_unsubscribe(self, _client, _channel) -> None:
        pass  # the SDK stops sending; nothing of ours to undo

    def on_parameters_subscribe(self, names) -> None:
        self.view.watched.update(names)

    def on_parameters_unsubscribe(self, names) -> None:
        self.view.watched.difference_update(names)

    def on_get_parameters(self, _client, names, request_id=None):
        return self.view.current(names)

    def on_set_parameters(self, _client, parameters, request_id=None):
        names = [p.name.removeprefix(PREFIX) for p in parameters]
        self.view.ask(ParameterRequest(names, [p.get_value() for p in parameters]))
        return self.view.current([p.name for p in parameters])


class LiveView:
    """The Foxglove server of one run and its channels; fed from the orchestrator's loop.

    ``robot_description``: the URDF; ``L1``, ``L2``: the leg's link lengths (m) for /tf;
    ``dt_ns``: the sample period."""

    def __init__(self, host: str, port: int, robot_description: str, L1: float, L2: float,
                 dt_ns: int):
        self.context = foxglove.Context()
        self.description_wanted = threading.Event()
        self.requests: queue.Queue[ParameterRequest] = queue.Queue()
        self._statuses: queue.Queue[str] = queue.Queue()  # errors the SDK's threads found
        # the controller's parameters by the client's names, replaced whole by the loop
        self.parameters: dict[str, foxglove.Parameter] = {}
        self.parameters_known = threading.Event()
        self.watched: set[str] = set()  # parameters some client subscribes to
        self._closed = False
        self.L1, self.L2, self.dt_ns = L1, L2, dt_ns
        self.channels = {topic: foxglove.Channel(topic, message_encoding="cdr",
                                                 schema=schema(type_name),
                                                 context=self.context)
                         for topic, type_name in GRAPH_TOPICS + DERIVED_TOPICS}
        self._description = string_cdr(robot_description)
        self._reference = ReferenceBuffer()
        self._joint_state = JointStateEncoder(JOINTS)
        self._guard = MessageGuard(dt_ns, need_position=True, need_effort=False)
        self.time_ns = 0  # the latest sample time seen
        self._broadcast_ns = -1
        self.logged = dict.fromkeys(self.channels, 0)
        self.malformed = 0  # /joint_states or /exo/reference bytes nothing was derived from
        self.server = foxglove.start_server(
            name="exo-adrc", host="127.0.0.1", port=0, context=self.context,
            capabilities=[Capability.Parameters, Capability.Time],
            supported_encodings=["cdr"], server_listener=_Listener(self),
            message_backlog_size=BACKLOG)
        try:
            self.guard = FrameGuard(host, port, self.server.port)
        except BaseException:
            self.server.stop()
            raise
        self._log("/robot_description", self._description)

    @property
    def port(self) -> int:
        """Where clients connect."""
        return self.guard.port

    # -- the loop's side -----------------------------------------------------------
    def deliver(self, topic: str, data: bytes) -> None:
        """One message taken from the graph: logged, and what derives from it. A topic
        not served is left out (the recorder hands over every topic it records: with
        command_interface forward_effort, the effort commands too)."""
        if topic not in self.channels:
            return
        stamp = _stamp_ns(data) if topic in _STAMPED or topic == "/clock" else None
        if stamp is not None and stamp > self.time_ns:
            self.time_ns = stamp
        self._log(topic, data, stamp if topic in _STAMPED else None)
        if topic == "/joint_states" and stamp is not None:
            index = (stamp + self.dt_ns // 2) // self.dt_ns
            self._reference.discard_before(index)  # past samples are never shown again
            self._derive(data, index)
        elif topic == "/exo/reference":
            try:
                self._reference.add(*reference_samples_from_cdr(data, self.dt_ns))
            except MalformedReference:
                self.malformed += 1

    def turn(self) -> None:
        """Once per loop: the URDF to a client that has just subscribed, the time."""
        if self.description_wanted.is_set():
            self.description_wanted.clear()
            self._log("/robot_description", self._description)
        while not self._statuses.empty():
            self.refuse(self._statuses.get_nowait())
        if self.time_ns != self._broadcast_ns:
            self._broadcast_ns = self.time_ns
            self.server.broadcast_time(self.time_ns)

    def pending(self) -> list[ParameterRequest]:
        """The parameter requests waiting for an answer."""
        found = []
        while True:
            try:
                found.append(self.requests.get_nowait())
            except queue.Empty:
                return found

    def update_parameters(self, parameters: dict[str, foxglove.Parameter]) -> None:
        """The controller's current parameters (the loop's refresh); those that changed
        go to the clients that subscribe to them."""
        old, self.parameters = self.parameters, dict(parameters)
        self.parameters_known.set()
        changed = [p for name, p in parameters.items()
                   if name not in old or old[name].get_value() != p.get_value()]
        if old and changed:
            self.server.publish_parameter_values(changed)

    def refuse(self, message: str) -> None:
        """A refused parameter value's reason, to the clients (level error)."""
        self.server.publish_status(message, foxglove.StatusLevel.Error)

    def summary(self) -> dict:
        """For metrics.json: where it served, the messages logged per topic, the clients
        and those disconnected for what they sent, by reason."""
        return {"port": self.port, "logged": dict(self.logged),
                "malformed": self.malformed, "clients": self.guard.clients,
                "clients_disconnected": dict(self.guard.refused)}

    def close(self) -> None:
        """Stop the server; a parameter request still waiting is let go."""
        if self._closed:
            return
        self._closed = True
        self.guard.close()
        # stop() waits for the SDK's tasks, which can wait for a client: never for long
        stopping = threading.Thread(target=self.server.stop, name="foxglove-stop",
                                    daemon=True)
        stopping.start()
        stopping.join(STOP_TIMEOUT_S)
        self.parameters_known.set()
        for request in self.pending():
            request.done.set()

    # -- the SDK's side ------------------------------------------------------------
    def current(self, names: list[str]) -> list[foxglove.Parameter]:
        """The current values of the client's ``names`` (all, when empty); before the
        controller has answered once, waits for it (no data flows before then)."""
        self.parameters_known.wait(PARAMETER_TIMEOUT_S)
        parameters = self.parameters
        if not names:
            return list(parameters.values())
        return [parameters[name] for name in names if name in parameters]

    def ask(self, request: ParameterRequest) -> None:
        """Queue ``request`` for the loop and wait until it has been made (an SDK
        thread); a request the controller has not answered in time is told as such."""
        if self._closed:
            return
        self.requests.put(request)
        if not request.done.wait(PARAMETER_TIMEOUT_S):
            # told by the loop: the SDK deadlocks when its server is called from here
            self._statuses.put(f"no answer from {NODE} within {PARAMETER_TIMEOUT_S:g} s to "
                               f"setting {', '.join(PREFIX + n for n in request.names)}")

    # -- inside ----------------------------------------------------------------------
    def _log(self, topic: str, data: bytes, stamp: int | None = None) -> None:
        self.channels[topic].log(data, log_time=self.time_ns if stamp is None else stamp)
        self.logged[topic] += 1

    def _derive(self, data: bytes, index: int) -> None:
        channels = self.channels
        tf = channels["/tf"].has_sinks()
        tracking = (channels["/exo/live/reference"].has_sinks()
                    or channels["/exo/live/error"].has_sinks())
        if not (tf or tracking):
            return
        # joints by name, and nothing from a sample the plant's guard would refuse (anyone
        # on the domain may publish one), as the recorder's /tf
        sample = self._guard.read(data)
        if sample is None:
            self.malformed += 1
            return
        _index, position, velocity, _effort = sample
        stamp = _stamp_ns(data)
        sec, nanosec = divmod(stamp, 1_000_000_000)
        if tf:
            self._log("/tf", encode_tf_message(
                sec, nanosec, frame_transforms(self.L1, self.L2, position[0], position[1])),
                stamp)
        if not tracking:
            return
        reference = self._reference.get(index)
        if reference is None:
            return
        hip, hip_rate, _, knee, knee_rate, _ = reference
        encode = self._joint_state.encode
        self._log("/exo/live/reference",
                  encode(sec, nanosec, (hip, knee), (hip_rate, knee_rate)), stamp)
        if len(velocity) == 2:
            self._log("/exo/live/error", encode(
                sec, nanosec, (hip - position[0], knee - position[1]),
                (hip_rate - velocity[0], knee_rate - velocity[1])), stamp)
