"""ROS 2 node ``exo_plant``: the simulated exoskeleton on /joint_states.

Publishes ``/joint_states`` (hip, knee: the encoders' position and velocity, and effort =
the actuator's torque applied up to that sample; exo_plant.simulator) stamped k dt, and
``/clock`` every ``clock_period``, at the last sample and at a hold; takes
``/joint_command`` (effort = torque, stamped with the sample it answers), or with
``command_interface: forward_effort`` std_msgs/Float64MultiArray on ``forward_effort.topic``
(/effort_controller/commands), as a ros2_control robot's JointGroupEffortController
(docs/ros2_control.md; in lockstep an unstamped one is refused). ``mode``
lockstep (the command for sample k integrates and publishes k+1, with resends, a give-up
and ``lockstep.hold_at``) or realtime (a 1 kHz timer integrates each due sample with the
latest command, under the ``command_timeout`` watchdog): the rules are
exo_plant.stepping's. Refused commands are counted, never applied, and reported on
/diagnostics every second. Services (std_srvs/Trigger): ``~/start`` once the start point
is known (``initial_state: reference``: the first sample of /exo/reference), ``~/resume``
from a hold, ``~/timing`` (exo_plant.timing's figures, JSON).

Safe torque off on the way out, whatever ends the process (the end of the run, SIGINT,
SIGTERM, the parent gone, a fault, a failed callback): :meth:`PlantNode.safe_stop`
integrates one more period with the torque off and publishes that sample (effort 0,
stamped after the last one), and ``exo_plant: torque`` on /diagnostics says "safe torque
off: REASON", as ros2_control's controllers command zero on deactivation. A plant
whose run never started publishes the diagnostics only (no torque was ever applied).

Run: ``python -m exo_plant.node --ros-args --params-file config/exo_defaults.yaml``.
"""
from __future__ import annotations

import json
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from exo_common import ros
from exo_common.cdr import JointStateEncoder
from exo_common.commands import command_topic
from exo_common.guard import EffortCommandGuard, MessageGuard
from exo_common.stamps import dt_to_ns
from exo_trajectory.messages import ReferenceReader

from . import stepping
from .params import PLANT_NODE_PARAM_SPECS
from .simulator import JOINTS, PlantConfig, PlantSimulator, StateDivergedError, at_rest_on
from .timing import TimingStats
from .watchdog import CommandWatchdog

_REFUSED = {stepping.AHEAD: "stamp_ahead", stepping.BACKWARDS: "stamp_backwards",
            stepping.UNSTAMPED: "stamp_missing"}


class PlantNode(Node):
    def __init__(self, **kwargs):
        super().__init__("exo_plant", **kwargs)
        self.lock = threading.Lock()
        values = ros.declare_from_specs(self, PLANT_NODE_PARAM_SPECS, self._on_parameter)
        self.config = PlantConfig.from_node_parameters(values)
        self.mode, dt = values["mode"], self.config.dt
        self.dt_ns = dt_to_ns(dt)
        self.clock_every = max(1, int(round(values["clock_period"] / dt)))
        self.resend_period = values["lockstep.resend_period"]
        self.command_timeout = values["lockstep.command_timeout"]
        self.watchdog = CommandWatchdog(values["command_timeout"], dt)
        self.forward_effort = values["command_interface"] == "forward_effort"
        self.guard = (EffortCommandGuard(self.dt_ns) if self.forward_effort else
                      MessageGuard(self.dt_ns, need_position=False, need_effort=True))
        self.sim = PlantSimulator.from_config(self.config)
        samples = int(round(values["duration"] / dt))
        self.timing = TimingStats(samples)
        topic = command_topic(values)
        self.rules = (stepping.RealtimeRules(self.sim, samples, self.watchdog, self.timing, topic)
                      if self.mode == "realtime" else
                      stepping.LockstepRules(self.sim, samples, topic))
        self._on_parameter("lockstep.hold_at", values["lockstep.hold_at"])
        self.references = ReferenceReader(self.dt_ns, self.get_logger())
        self.start_point, self._reference_sub = None, None
        if self.config.initial_state == "explicit":
            self.start_point = (self.config.initial_position, self.config.initial_velocity)
        else:
            self._reference_sub = self.create_subscription(
                JointTrajectory, "/exo/reference", self._on_reference, ros.REFERENCE_QOS,
                raw=True)
        self.state_pub = ros.hot_publisher(self, JointState, "/joint_states", ros.STATE_QOS)
        self.clock_pub = self.create_publisher(Clock, "/clock", ros.CLOCK_QOS)
        self.hot_path = ros.HotPath(self)
        message, qos = ((Float64MultiArray, ros.EFFORT_COMMAND_QOS) if self.forward_effort
                        else (JointState, ros.COMMAND_QOS))
        self.hot_path.subscribe(message, topic, self._on_command, qos)
        for service, handler in (("~/start", self._on_start), ("~/resume", self._on_resume),
                                 ("~/timing", self._on_timing)):
            self.create_service(Trigger, service, handler)
        self.diagnostics_pub = ros.diagnostics_publisher(self, self._on_diagnostics_timer)
        self._encoder, self._clock_msg, self._timer = JointStateEncoder(JOINTS), Clock(), None
        self._started = False  # sample 0 was published
        self._ended: str | None = None  # why the run ended, once it has

    def _on_parameter(self, name: str, value) -> None:
        if name == "lockstep.command_timeout":
            self.command_timeout = value
        elif name == "command_timeout":
            self.watchdog.timeout = value
        elif name == "lockstep.resend_period":
            self.resend_period = value
        elif name == "lockstep.hold_at" and self.mode == "lockstep":
            with self.lock:
                self.rules.hold_at(value)

    # -- start and end -------------------------------------------------------
    def _on_reference(self, data: bytes) -> None:
        chunk = None if self.start_point is not None else self.references.read(data)
        if chunk is not None and chunk[0] == 0 and chunk[1]:
            self.start_point = at_rest_on(chunk[1][0])

    def _on_start(self, _request, response):
        with self.lock:
            if self.rules.running:  # a repeated request (the first reply was lost): no error
                response.success, response.message = True, "already running"
            elif self.rules.finished or self.start_point is None:
                response.success, response.message = False, (
                    "the run has ended" if self.rules.finished else
                    "waiting for the first /exo/reference sample (initial_state: reference)")
            else:
                response.success, response.message = True, self._start()
                self.get_logger().info(f"started: {response.message}")
        return response

    def _start(self) -> str:
        self.sim.reset(*self.start_point)
        self._started = True
        if self._reference_sub is not None:
            self.destroy_subscription(self._reference_sub)
            self._reference_sub = None
        self._publish_state()
        # realtime: rcl's timer fires at multiples of dt after its creation, now; the
        # schedule takes that phase, so a wake-up never comes before its sample
        self.rules.start(time.perf_counter())
        self._timer = (self.hot_path.timer(self.config.dt, self._tick) if self.mode == "realtime"
                       else self.create_timer(min(self.resend_period, 0.05), self._watch))
        return f"{self.mode} run of {self.rules.samples} samples"

    def _on_resume(self, _request, response):
        with self.lock:
            response.success = self.mode == "lockstep" and self.rules.resume(time.perf_counter())
            if response.success:
                self._publish_state()
            response.message = (f"resumed at sample {self.sim.k}" if response.success
                                else "not holding")
        return response

    def _finish(self, reason: str = "end of the run") -> None:
        if self._ended is None:
            self._ended = reason
        self.rules.stop()
        if self._timer is not None:
            # cancel, not destroy: the timer may belong to the other thread's wait set;
            # the node destroys it at shutdown
            self._timer.cancel()
            if self._timer in self.hot_path.timers:
                self.hot_path.cancel_timer(self._timer)
            self._timer = None

    def _stop(self, reason: str) -> ros.StopNode:
        self._finish(reason)
        return ros.StopNode(1, f"{reason}; ending the run")

    def safe_stop(self, reason: str) -> None:
        """The last act of the process (run_node calls it, whatever ends it): torque off,
        one period integrated without torque and published, and why on /diagnostics.
        ``reason`` is run_node's (a signal's name, the parent gone, a failure); the run's
        own end, when it came first, is the reason given."""
        with self.lock:
            self._finish(reason)
            why, sim = self._ended, self.sim
            held = ""
            if self._started:
                sim.torque_off()
                try:
                    sim.step(0.0, 0.0)
                except StateDivergedError as err:  # not even without torque: nothing to show
                    held = f"; no sample published: {err}"
                else:
                    self._publish_state(sim.applied)
            else:
                held = "; the run had not started"
            message = f"safe torque off: {why}"
            level = DiagnosticStatus.OK if why == "end of the run" else DiagnosticStatus.ERROR
            report = DiagnosticArray(status=[DiagnosticStatus(
                level=level, name="exo_plant: torque", hardware_id="exo_plant",
                message=message + held,
                values=[KeyValue(key="reason", value=why),
                        KeyValue(key="sample", value=str(sim.k) if self._started else "")])])
            ros.set_stamp(report.header.stamp, sim.k, self.dt_ns)
        self.diagnostics_pub.publish(report)
        if level == DiagnosticStatus.OK:
            self.get_logger().info(f"{message} at sample {sim.k}{held}")
        else:
            self.get_logger().error(f"{message} at sample {sim.k}{held}")

    # -- the run -------------------------------------------------------------
    def _publish_state(self, effort=None) -> None:
        """Publish the current sample; ``effort`` defaults to the rules' applied torque."""
        sim = self.sim
        measured = sim.measured
        sec, nanosec = divmod(sim.k * self.dt_ns, 1_000_000_000)
        if effort is None:
            effort = self.rules.applied
        self.state_pub.publish(self._encoder.encode(
            sec, nanosec, measured[:2], measured[2:], effort))
        self.timing.published(sim.k, time.perf_counter())
        if sim.k % self.clock_every == 0 or sim.k == self.rules.samples - 1:
            self._publish_clock()

    def _publish_clock(self) -> None:
        clock = self._clock_msg.clock
        clock.sec, clock.nanosec = divmod(self.sim.k * self.dt_ns, 1_000_000_000)
        self.clock_pub.publish(self._clock_msg)

    def _on_command(self, data: bytes) -> None:
        with self.lock:
            command = self.rules.running and self.guard.read(data)
            if not command:
                return  # not running, or refused and counted; never applied
            try:
                outcome = self.rules.command(command[0], command[3], time.perf_counter())
            except StateDivergedError as err:
                raise self._stop(str(err)) from None
            if outcome == stepping.PUBLISH:
                self._publish_state()
            elif outcome == stepping.HOLD:
                self._publish_clock()  # tells the orchestrator where it holds
            elif outcome == stepping.FINISHED:
                self._finish()
            elif outcome in _REFUSED:
                self.guard.refuse(_REFUSED[outcome])

    def _watch(self) -> None:
        """Lockstep: publish the waiting sample again; give up after the timeout."""
        with self.lock:
            verdict = self.rules.watch(time.perf_counter(), self.resend_period,
                                       self.command_timeout)
            if verdict == stepping.RESEND:
                self._publish_state()
            elif verdict == stepping.GIVE_UP:
                raise self._stop(self.rules.reason)

    def _tick(self) -> None:
        """Realtime: integrate and publish every sample that is due."""
        with self.lock:
            rules, now = self.rules, time.perf_counter()
            due = rules.due(now)
            if due == stepping.FELL_BEHIND:
                raise self._stop(rules.reason)
            for _ in range(due):
                try:
                    change = rules.step(now)
                except StateDivergedError as err:
                    raise self._stop(str(err)) from None
                # logged on a change only, never per tick; one call site per severity
                # (rclpy refuses a second severity at a call site, and the sample would
                # go unpublished)
                if change == stepping.RESTORED:
                    self.get_logger().info(rules.describe(change))
                elif change != stepping.KEPT:
                    self.get_logger().warning(rules.describe(change))
                if rules.finished:
                    self._finish()
                    return
                self._publish_state()

    def _on_diagnostics_timer(self) -> None:
        with self.lock:
            report = DiagnosticArray(status=[ros.input_status(
                "exo_plant", self.guard, {"watchdog_ticks": self.timing.watchdog_ticks,
                                          "sample": self.sim.k,
                                          "refused_reference": self.references.refused})])
            ros.set_stamp(report.header.stamp, self.sim.k, self.dt_ns)
        self.diagnostics_pub.publish(report)

    def _on_timing(self, _request, response):
        response.success = True
        response.message = json.dumps(dict(
            self.timing.summary(self.mode, self.config.dt),
            refused_messages=dict(self.guard.refused), accepted_messages=self.guard.accepted))
        return response


def main(args=None) -> int:
    return ros.run_node(PlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
