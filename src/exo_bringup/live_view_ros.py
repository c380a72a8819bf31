"""The ROS side of ``exo run --foxglove``: raw subscriptions drained into the
:class:`~exo_bringup.live_view.LiveView` once per turn of the orchestrator's loop, and
the clients' parameter sets made through exo_controller's standard parameter
services, as ``ros2 param`` does (the node validates; its refusal is the reply), and the
controller's parameters read for the clients' gets: once the controller is up, after
each set, and every REFRESH_S while a client subscribes to parameter updates. One set (the
sets queued meanwhile merged into it) or one read is in flight at a time: the
controller's services share its process with the 1 kHz path. A failed request is counted
and told to the clients; it never ends the run (the executor would re-raise it).

Everything here runs on the orchestrator's loop thread: the subscriptions live on a node
no executor spins (taken with exo_common.rclpy_private.take_all, as the recorder's), and
a request becomes a task of the orchestrator's executor that awaits the service
replies while the loop goes on.
"""
from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from exo_common import rclpy_private
from exo_common.ros import (
    CLOCK_QOS,
    COMMAND_QOS,
    EFFORT_COMMAND_QOS,
    REFERENCE_QOS,
    REPORT_QOS,
    STATE_QOS,
)

from .live_view import (
    NODE,
    PREFIX,
    SHOWN_TYPES,
    LiveView,
    ParameterRefused,
    from_client,
    ros_name,
    to_client,
)

REFRESH_S = 1.0  # between reads of the controller's parameters
# a read or set still unanswered after this is given up (a request sent just as the
# services were discovered can go unanswered): a read is made again
STALE_S = 2.0
# the effort command topic, whatever its name, is the one not listed
_EFFORT = (Float64MultiArray, EFFORT_COMMAND_QOS)
_MESSAGE_TYPES = {"/exo/reference": (JointTrajectory, REFERENCE_QOS),
                  "/joint_states": (JointState, STATE_QOS),
                  "/joint_command": (JointState, COMMAND_QOS),
                  "/exo/metrics": (DiagnosticArray, REPORT_QOS),
                  "/exo/eso": (JointState, COMMAND_QOS),
                  "/diagnostics": (DiagnosticArray, REPORT_QOS),
                  "/clock": (Clock, CLOCK_QOS)}


class LiveViewFeed:
    """Feeds ``view`` from raw subscriptions on ``node`` (never spun) and answers its
    parameter requests with ``parameters`` (an AsyncParameterClient of exo_controller)
    in tasks of ``executor``. The ``shared`` topics are not subscribed to: the recorder
    hands them over (BagRecorder's ``tap``), so that each sample reaches this process
    once."""

    def __init__(self, view: LiveView, node, parameters, executor, shared=()):
        rclpy_private.implementation()  # drain() takes through rclpy's private API
        self.view = view
        self.node = node
        self.parameters = parameters
        self.executor = executor
        self.accepted = 0  # parameter values the controller took
        self.refused = 0  # values refused, here or by the controller
        self.failed = 0  # reads and sets that raised or went unanswered
        self._types: dict[str, int] | None = None  # the controller's parameters' ROS types
        self._refreshed = -math.inf  # when the last read was started (perf_counter)
        self._refreshing = False
        self._waiting: list = []  # ParameterRequests queued behind the set in flight
        self._setting: tuple | None = None  # (when it was sent, its requests)
        self._subscriptions = []
        # /exo/reference first: a sample's chunk is then in before the sample (the order
        # the topics are drained in)
        for topic, _type_name in sorted(view.graph_topics,
                                        key=lambda row: row[0] != "/exo/reference"):
            if topic in shared:
                continue
            msg_type, qos = _MESSAGE_TYPES.get(topic, _EFFORT)
            profile = QoSProfile(depth=qos.depth, reliability=qos.reliability,
                                 durability=qos.durability)
            self._subscriptions.append((topic, node.create_subscription(
                msg_type, topic, _unused, profile, raw=True)))

    def drain(self) -> None:
        """Everything waiting to the view; the parameter requests to tasks."""
        deliver = self.view.deliver
        for topic, subscription in self._subscriptions:
            rclpy_private.take_all(subscription, lambda data, t=topic: deliver(t, data))
        self.view.turn()
        now = time.perf_counter()
        self._waiting += self.view.pending()
        if self._setting is not None and now - self._setting[0] > STALE_S:
            self._fail(self._setting[1], "no answer")
        if self._setting is None and self._waiting:
            batch = [request for request in self._waiting if request.send()]
            for request in self._waiting:  # the cancelled ones: their client was told
                if request not in batch:
                    request.done.set()
            self._waiting = []
            if batch:
                self._setting = (now, batch)
                self.executor.create_task(self._set(self._setting))
            return
        due = self._types is None or self.view.watched
        if (due and self._setting is None
                and now - self._refreshed > (STALE_S if self._refreshing else REFRESH_S)
                and self.parameters.services_are_ready()):
            self._refreshed, self._refreshing = now, True
            self.executor.create_task(self._refresh())

    def summary(self) -> dict:
        return dict(self.view.summary(), parameters_accepted=self.accepted,
                    parameters_refused=self.refused, parameter_requests_failed=self.failed)

    async def _refresh(self) -> None:
        try:
            await self._read()
        except Exception as err:  # told and counted: the executor would end the run
            self._fail((), err)
        finally:
            self._refreshing = False

    async def _read(self) -> None:
        """Read every parameter of the controller into the view (the names once)."""
        if self._types is None:
            listed = await self.parameters.list_parameters()
            names = sorted(listed.result.names)
        else:
            names = sorted(self._types)
        response = await self.parameters.get_parameters(names)
        self._types = {name: value.type for name, value in zip(names, response.values,
                                                                strict=True)}
        self.view.update_parameters({
            PREFIX + name: to_client(name, value.type, parameter_value_to_python(value))
            for name, value in zip(names, response.values, strict=True)
            if value.type in SHOWN_TYPES})

    async def _set(self, setting: tuple) -> None:
        """Set what the clients asked for (a later value of a name wins), refusing what
        cannot be set; then read the values back, so that the replies hold the current
        ones."""
        requests = setting[1]
        try:
            if self._types is None:
                self.view.refuse(f"{NODE} is not running yet: nothing was set")
                return
            wanted = {}
            for request in requests:
                wanted.update(zip(request.names, request.values, strict=True))
            await self._set_values(self._types, wanted)
            await self._read()
        except Exception as err:  # told and counted: the executor would end the run
            self._fail(requests, err)
        finally:
            if self._setting is setting:  # not given up meanwhile
                self._setting = None
            for request in requests:
                request.done.set()

    async def _set_values(self, types: dict[str, int], wanted: dict) -> None:
        parameters = []
        for client_name, value in wanted.items():
            try:
                name = ros_name(client_name)
                if name not in types:
                    raise ParameterRefused(f"{NODE} has no parameter {name!r}")
                parameters.append(Parameter(name, Parameter.Type(types[name]),
                                            from_client(types[name], value)))
            except ParameterRefused as err:
                self._refuse(client_name, value, str(err))
        if not parameters:
            return
        response = await self.parameters.set_parameters(parameters)
        for parameter, result in zip(parameters, response.results, strict=True):
            if result.successful:
                self.accepted += 1
            else:
                self._refuse(PREFIX + parameter.name, parameter.value, result.reason)

    def _refuse(self, client_name: str, value, reason: str) -> None:
        self.refused += 1
        self.view.refuse(f"{client_name} = {value!r} refused: {reason}")

    def _fail(self, requests, err) -> None:
        """A read or a set that raised or went unanswered: counted and told; a set given
        up lets its clients' threads go."""
        self.failed += 1
        names = ", ".join(n for request in requests for n in request.names)
        self.view.refuse(f"{'setting ' + names if names else 'reading the parameters'} of "
                         f"{NODE} failed: {err}")
        if self._setting is not None and self._setting[1] is requests:
            self._setting = None
            for request in requests:
                request.done.set()


def _unused(_msg) -> None:
    """Subscriptions need a callback; this node is never spun, so it never runs."""
