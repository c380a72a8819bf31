"""``exo run --foxglove``: the run served live to Foxglove through the Foxglove SDK's
WebSocket server (protocol subprotocol ``foxglove.sdk.v1``), on an ephemeral loopback
port behind :class:`~exo_bringup.ws_guard.FrameGuard`, which holds the public address
and disconnects and counts a client that sends what the protocol does not take.

No rclpy here: the orchestrator's loop hands this every message it takes from its raw
subscriptions (:meth:`LiveView.deliver`, the CDR bytes as the graph carries them), and
the channels log those bytes unchanged (message encoding ``cdr``, schema encoding
``ros2msg``, the definitions rosbags generates), /exo/reference excepted: its chunks are
only read (their ~38 KB would fill a slow client's backlog), and /exo/live/reference
carries the reference per sample. With command_interface forward_effort the effort
command topic (std_msgs/msg/Float64MultiArray) is served in place of /joint_command.
From each /joint_states sample the plant's guard accepts, within the run, it
derives, while a client subscribes to them, /tf (the leg's frames, exo_plant.kinematics)
and /exo/live/reference and /exo/live/error (sensor_msgs/JointState: the reference at
that sample, and the tracking error yd - y with its rate, for plots against the
measured position). /robot_description (the URDF) is logged again whenever a client
subscribes to it, so a late client still gets it.

Every message is logged at its sample time (a per-sample topic's own stamp when it lies
within the run, any other at the latest sample time seen: that of the accepted
/joint_states samples and of /clock, within the run, so that no stray stamp moves the
timeline ahead) and the server broadcasts that time (the ``time`` capability): the
client's timeline is the run's sample time, in which the /tf stamps are, in lockstep and
in realtime alike.

Parameters: exo_controller's ROS parameters appear to the client as
``exo_controller.<name>`` (``exo_controller.controller_type``,
``exo_controller.pd.kp``, ...), read-only unless the run allows sets (``exo run
--foxglove-allow-set``): the SDK's Parameters capability has no read-only form, so a set
is then refused here, before anything is queued, with READ_ONLY as its reason (a status
message, counted, one line in the log). The SDK calls the listener on its own threads and
sends nothing else to that client until it returns, so a get is answered from the
values the orchestrator's loop keeps (read once the controller is up, after each set,
and every second while a client subscribes to parameter updates, to which a change, a
``--switch`` included, is then pushed: the reads cost the controller's process, so
only while someone watches), and
a set is queued (:class:`ParameterRequest`) for the loop to make through the ROS
parameter services (exo_bringup.live_view_ros), one set in flight at a time, where the
controller's own validation applies; only the controller's parameters that may change
while it runs can be set (:func:`ros_name`). The SDK thread waits at most
PARAMETER_TIMEOUT_S for it; a set not sent by then is cancelled, never made later. A
refused value goes back with its reason as a status message (level error), and the reply
holds the parameter's current value.
"""
from __future__ import annotations

import contextlib
import logging
import math
import queue
import threading
from dataclasses import dataclass, field
from pathlib import Path

import foxglove
from foxglove.websocket import Capability

from exo_common.cdr import (
    JointStateEncoder,
    effort_stamp_ns,
    encode_string,
    leading_stamp_ns,
)
from exo_common.errors import UsageError
from exo_common.guard import MessageGuard
from exo_common.stamps import JOINTS
from exo_controller.params import CONTROLLER_NODE_PARAM_SPECS
from exo_plant.kinematics import tf_message
from exo_trajectory.buffer import MalformedReference, ReferenceBuffer, reference_samples_from_cdr

from .ws_guard import LOG, FrameGuard

NODE = "exo_controller"
PREFIX = NODE + "."  # a controller parameter's name as the client sees it
PARAMETER_TIMEOUT_S = 2.0  # an SDK thread waits this long for the loop's answer
# messages queued per client (the SDK drops the oldest beyond): about 1.5 s of every topic
# in realtime (~6 messages a sample at 1 kHz), a fraction of a second in lockstep; nearly
# all per-sample messages of a few hundred bytes (/exo/reference's ~38 KB chunks are not
# served), so a few MB per client
BACKLOG = 10_000
STOP_TIMEOUT_S = 2.0
READ_ONLY = "parameters are read-only: start exo run with --foxglove-allow-set"

# (topic, type) taken from the graph and logged as they are, /exo/reference only read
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
EFFORT_TYPE = "std_msgs/msg/Float64MultiArray"  # forward_effort's command topic
_NOT_SERVED = ("/exo/reference",)
SERVED_TOPICS = tuple(topic for topic, _ in GRAPH_TOPICS + DERIVED_TOPICS
                      if topic not in _NOT_SERVED)  # with the commands on /joint_command


def graph_topics(command_topic: str) -> tuple[tuple[str, str], ...]:
    """GRAPH_TOPICS of a run whose controller commands on ``command_topic`` (an effort
    topic, Float64MultiArray, takes /joint_command's place)."""
    if command_topic == "/joint_command":
        return GRAPH_TOPICS
    return tuple((command_topic, EFFORT_TYPE) if topic == "/joint_command" else (topic, t)
                 for topic, t in GRAPH_TOPICS)


def schema(type_name: str) -> foxglove.Schema:
    """The ROS 2 message definition of ``type_name`` (with its dependencies, as rosbag2
    and the ROS 2 bridge give them)."""
    from rosbags.typesys import Stores, get_typestore

    text, _digest = get_typestore(Stores.ROS2_JAZZY).generate_msgdef(type_name, ros_version=2)
    return foxglove.Schema(name=type_name, encoding="ros2msg", data=text.encode())


@contextlib.contextmanager
def refusals_logged_to(path: Path):
    """The live view's refusals (clients and parameter sets), one line each, appended to
    ``path`` while this lasts (exo run: OUT/logs/foxglove.log)."""
    handler = logging.FileHandler(path)
    handler.setFormatter(logging.Formatter("%(asctime)s %(message)s"))
    LOG.addHandler(handler)
    try:
        yield
    finally:
        LOG.removeHandler(handler)
        handler.close()


# -- parameters: ROS values <-> the client's --------------------------------------------
# rcl_interfaces/msg/ParameterType codes
BOOL, INTEGER, DOUBLE, STRING = 1, 2, 3, 4
BOOL_ARRAY, INTEGER_ARRAY, DOUBLE_ARRAY, STRING_ARRAY = 6, 7, 8, 9
_TYPE_NAMES = {BOOL: "a bool", INTEGER: "an integer", DOUBLE: "a float", STRING: "a string",
               BOOL_ARRAY: "a list of bools", INTEGER_ARRAY: "a list of integers",
               DOUBLE_ARRAY: "a list of floats", STRING_ARRAY: "a list of strings"}
SHOWN_TYPES = frozenset(_TYPE_NAMES)  # those the client's parameters can hold
# what a client may set: the controller's parameters that may change while it runs
_SETTABLE = frozenset(s.name for s in CONTROLLER_NODE_PARAM_SPECS if not s.read_only)
_FIXED = frozenset(s.name for s in CONTROLLER_NODE_PARAM_SPECS if s.read_only)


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


def ros_name(client_name: str) -> str:
    """The controller's parameter a client may set as ``client_name``; ParameterRefused
    saying why not (no prefix, read-only, not one of the controller's own)."""
    if not client_name.startswith(PREFIX):
        raise ParameterRefused(f"not a parameter of {NODE} (those are {PREFIX}<name>)")
    name = client_name.removeprefix(PREFIX)
    if name in _FIXED:
        raise ParameterRefused(f"read-only: fixed once {NODE} runs")
    if name not in _SETTABLE:
        raise ParameterRefused(f"not settable live (not one of {NODE}'s own parameters)")
    return name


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
    """A client's set, waiting for the loop's answer: ``names`` are the client's names,
    ``values`` its values. ``state`` goes queued -> sent (the loop took it) or queued ->
    cancelled (the SDK thread gave up first), under ``lock``."""

    names: list[str]
    values: list
    done: threading.Event = field(default_factory=threading.Event)
    state: str = "queued"
    lock: threading.Lock = field(default_factory=threading.Lock)

    def send(self) -> bool:
        """The loop takes it; False when it was cancelled (then it is dropped)."""
        with self.lock:
            if self.state == "cancelled":
                return False
            self.state = "sent"
            return True

    def cancel(self) -> bool:
        """The SDK thread gives up on it; False when the loop has already sent it."""
        with self.lock:
            if self.state == "queued":
                self.state = "cancelled"
            return self.state == "cancelled"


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
        names = [p.name for p in parameters]
        if not self.view.allow_set:
            self.view.refuse_read_only(names)
        else:
            self.view.ask(ParameterRequest(names, [p.get_value() for p in parameters]))
        return self.view.current(names)


class LiveView:
    """The Foxglove server of one run and its channels; fed from the orchestrator's loop.

    ``robot_description``: the URDF; ``L1``, ``L2``: the leg's link lengths (m) for /tf;
    ``dt_ns``: the sample period; ``samples``: the run's sample count (no sample time
    beyond it is taken); ``command_topic``: where the controller's commands go;
    ``token`` and ``origins``: what a browser's page connects with
    (:class:`~exo_bringup.ws_guard.Admission`); ``allow_set``: whether clients may set
    the controller's parameters (else they are read-only)."""

    def __init__(self, host: str, port: int, robot_description: str, L1: float, L2: float,
                 dt_ns: int, samples: int, command_topic: str = "/joint_command", *,
                 token: str | None = None, origins=(), allow_set: bool = False):
        self.context = foxglove.Context()
        self.allow_set = allow_set
        self.read_only_refused = 0  # set requests refused: the run does not allow sets
        self._read_only_lock = threading.Lock()  # the SDK's threads count them
        self.description_wanted = threading.Event()
        self.requests: queue.Queue[ParameterRequest] = queue.Queue()
        self._statuses: queue.Queue[str] = queue.Queue()  # errors the SDK's threads found
        # the controller's parameters by the client's names, replaced whole by the loop
        self.parameters: dict[str, foxglove.Parameter] = {}
        self.parameters_known = threading.Event()
        self.watched: set[str] = set()  # parameters some client subscribes to
        self._closed = False
        self.L1, self.L2, self.dt_ns = L1, L2, dt_ns
        self.samples, self._end_ns = samples, samples * dt_ns
        self.graph_topics = graph_topics(command_topic)
        self.channels = {topic: foxglove.Channel(topic, message_encoding="cdr",
                                                 schema=schema(type_name),
                                                 context=self.context)
                         for topic, type_name in self.graph_topics + DERIVED_TOPICS
                         if topic not in _NOT_SERVED}
        # a per-sample topic's stamp reader (the log time), /clock's too
        self._stamps = {command_topic: (leading_stamp_ns if command_topic == "/joint_command"
                                        else effort_stamp_ns),
                        "/exo/eso": leading_stamp_ns, "/clock": leading_stamp_ns}
        self._description = encode_string(robot_description)
        self._reference = ReferenceBuffer()
        self._joint_state = JointStateEncoder(JOINTS)
        self._guard = MessageGuard(dt_ns, need_position=True, need_effort=False)
        self.time_ns = 0  # the latest sample time seen
        self._broadcast_ns = -1
        self.logged = dict.fromkeys(self.channels, 0)
        # /joint_states or /exo/reference bytes nothing was derived from (refused, or their
        # time outside the run)
        self.malformed = 0
        self.server = foxglove.start_server(
            name="exo-adrc", host="127.0.0.1", port=0, context=self.context,
            capabilities=[Capability.Parameters, Capability.Time],
            supported_encodings=["cdr"], server_listener=_Listener(self),
            message_backlog_size=BACKLOG)
        try:
            self.guard = FrameGuard(host, port, self.server.port, token, origins)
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
        not served is left out. Anyone on the domain may publish, so a stamp counts only
        within the run, a /joint_states sample only once the plant's guard accepts it."""
        if topic == "/exo/reference":
            try:
                self._reference.add(*reference_samples_from_cdr(data, self.dt_ns))
            except MalformedReference:
                self.malformed += 1
            return
        if topic == "/joint_states":
            self._sample(data)
            return
        if topic not in self.channels:
            return
        read = self._stamps.get(topic)
        stamp = None if read is None else read(data)
        if stamp is not None and stamp > self._end_ns:
            stamp = None
        if topic == "/clock":
            if stamp is not None and stamp > self.time_ns:
                self.time_ns = stamp
            stamp = None  # logged at the latest sample time, as the unstamped topics
        self._log(topic, data, stamp)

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
                "clients_disconnected": dict(self.guard.refused),
                "allow_set": self.allow_set,
                "parameter_sets_read_only": self.read_only_refused}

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

    def refuse_read_only(self, names: list[str]) -> None:
        """A client's set when the run does not allow sets: nothing is queued; counted,
        logged, and the clients told by the loop (an SDK thread must not call the
        server)."""
        message = f"{', '.join(names) or 'nothing'} not set: {READ_ONLY}"
        with self._read_only_lock:
            self.read_only_refused += 1
        LOG.warning("refused a parameter set: %s", message)
        self._statuses.put(message)

    def ask(self, request: ParameterRequest) -> None:
        """Queue ``request`` for the loop and wait until it has been made (an SDK
        thread). One the loop has not sent in time is cancelled, and the client told
        nothing was set; one sent is waited for once more (the loop gives up on a set
        unanswered after live_view_ros.STALE_S)."""
        if self._closed:
            return
        self.requests.put(request)
        if request.done.wait(PARAMETER_TIMEOUT_S):
            return
        names = ", ".join(request.names)
        # told by the loop: the SDK deadlocks when its server is called from here
        if request.cancel():
            self._statuses.put(f"{NODE} busy for {PARAMETER_TIMEOUT_S:g} s: {names} not set")
        elif not request.done.wait(PARAMETER_TIMEOUT_S):
            self._statuses.put(f"no answer from {NODE} within {2 * PARAMETER_TIMEOUT_S:g} s "
                               f"to setting {names}: it may yet apply")

    # -- inside ----------------------------------------------------------------------
    def _log(self, topic: str, data: bytes, stamp: int | None = None) -> None:
        self.channels[topic].log(data, log_time=self.time_ns if stamp is None else stamp)
        self.logged[topic] += 1

    def _sample(self, data: bytes) -> None:
        """A /joint_states message: its time and what derives from it only when the
        plant's guard accepts it (joints by name, finite) at a sample of the run."""
        sample = self._guard.read(data)
        stamp = leading_stamp_ns(data)
        if sample is None or stamp is None or not 0 <= sample[0] <= self.samples:
            self.malformed += 1
            self._log("/joint_states", data)
            return
        index, position, velocity, _effort = sample
        if stamp > self.time_ns:
            self.time_ns = stamp
        self._log("/joint_states", data, stamp)
        self._reference.discard_before(index)  # past samples are never shown again
        self._derive(stamp, index, position, velocity)

    def _derive(self, stamp: int, index: int, position, velocity) -> None:
        channels = self.channels
        tf = channels["/tf"].has_sinks()
        tracking = (channels["/exo/live/reference"].has_sinks()
                    or channels["/exo/live/error"].has_sinks())
        if not (tf or tracking):
            return
        sec, nanosec = divmod(stamp, 1_000_000_000)
        if tf:
            self._log("/tf", tf_message(self.L1, self.L2, stamp, position[0], position[1]),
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
