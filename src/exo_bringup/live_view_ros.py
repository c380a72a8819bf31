"""The ROS side of ``exo run --foxglove``: raw subscriptions drained into the
:class:`~exo_bringup.live_view.LiveView` once per turn of the orchestrator's loop, and
the clients' parameter sets made through exo_controller's standard parameter
services, as ``ros2 param`` does (the node validates; its refusal is the reply), and the
controller's parameters read for the clients' gets: once the controller is up, after
each set, and every REFRESH_S while a client subscribes to parameter updates.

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
from trajectory_msgs.msg import JointTrajectory

from exo_common import rclpy_private
from exo_common.ros import CLOCK_QOS, COMMAND_QOS, REFERENCE_QOS, REPORT_QOS, STATE_QOS

from .live_view import (
    GRAPH_TOPICS,
    NODE,
    PREFIX,
    LiveView,
    ParameterRefused,
    from_client,
    to_client,
)

REFRESH_S = 1.0  # between reads of the controller's parameters
# a read still unanswered after this is given up (a request sent just as the services
# were discovered can go unanswered) and made again
STALE_S = 2.0
_MESSAGE_TYPES = {"/joint_states": (JointState, STATE_QOS),
                  "/joint_command": (JointState, COMMAND_QOS),
                  "/exo/reference": (JointTrajectory, REFERENCE_QOS),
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
        self._types: dict[str, int] | None = None  # the controller's parameters' ROS types
        self._refreshed = -math.inf  # when the last read was started (perf_counter)
        self._refreshing = False
        self._subscriptions = []
        for topic, _type_name in GRAPH_TOPICS:
            if topic in shared:
                continue
            msg_type, qos = _MESSAGE_TYPES[topic]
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
        due = self._types is None or self.view.watched
        if (due and now - self._refreshed > (STALE_S if self._refreshing else REFRESH_S)
                and self.parameters.services_are_ready()):
            self._refreshed, self._refreshing = now, True
            self.executor.create_task(self._refresh())
        for request in self.view.pending():
            self.executor.create_task(self._set(request))

    def summary(self) -> dict:
        return dict(self.view.summary(), parameters_accepted=self.accepted,
                    parameters_refused=self.refused)

    async def _refresh(self) -> None:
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
            for name, value in zip(names, response.values, strict=True)})
        self._refreshing = False

    async def _set(self, request) -> None:
        """Set what the client asked for, refusing what cannot be set; then read the
        values back, so that the reply holds the current ones."""
        try:
            if self._types is None:
                self.view.refuse(f"{NODE} is not running yet: nothing was set")
                return
            await self._set_values(self._types, request.names, request.values)
            await self._refresh()
        finally:
            request.done.set()

    async def _set_values(self, types: dict[str, int], names: list[str], values: list) -> None:
        wanted = []
        for name, value in zip(names, values, strict=True):
            if name not in types:
                self._refuse(name, value, f"{NODE} has no parameter {name!r}")
                continue
            try:
                wanted.append(Parameter(name, value=from_client(types[name], value)))
            except ParameterRefused as err:
                self._refuse(name, value, str(err))
        if not wanted:
            return
        response = await self.parameters.set_parameters(wanted)
        for parameter, result in zip(wanted, response.results, strict=True):
            if result.successful:
                self.accepted += 1
            else:
                self._refuse(parameter.name, parameter.value, result.reason)

    def _refuse(self, name: str, value, reason: str) -> None:
        self.refused += 1
        self.view.refuse(f"{PREFIX}{name} = {value!r} refused: {reason}")


def _unused(_msg) -> None:
    """Subscriptions need a callback; this node is never spun, so it never runs."""
