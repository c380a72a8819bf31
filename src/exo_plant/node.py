"""ROS 2 node ``exo_plant``: the simulated exoskeleton on /joint_states.

Publishes ``/joint_states`` (sensor_msgs/JointState: names hip, knee; position,
velocity, and effort = the torque applied up to that sample) stamped with the
sample time k dt, and ``/clock`` every ``clock_period`` and at the last sample. Subscribes
``/joint_command`` (effort = torque [hip, knee], stamped with the sample it
answers).

``lockstep``: sample k+1 is integrated and published when the command for
sample k arrives, so a run is deterministic. If it does not come within
``lockstep.resend_period`` the sample is published again (the controller answers
a repeated sample with its command again); after ``lockstep.command_timeout``
the node ends with an error. With ``lockstep.hold_at`` = T the plant stops
before publishing the first sample at or after T, publishes /clock at that
sample's time and waits for ``~/resume``: the orchestrator changes parameters
there, so a change lands exactly on that sample.

``realtime``: a 1 kHz wall-clock timer integrates with the latest command held
and publishes. Sample 1 is due at the timer's period in which the first tick
comes and sample k (k - 1) dt later on the monotonic clock: a wake-up that comes
after a missed period integrates and publishes every sample that is due, so
sample time stays locked to wall time (more than 1 s behind, the node ends with
an error). The node measures tick gaps, lateness, state-to-command latency,
commands that came after their tick and ticks that had no fresh command. A
watchdog cuts the torque to zero from the first tick after ``command_timeout``
without a fresh command (safe torque off), and counts those ticks; it judges
each sample at its due time.

Commands that are malformed, for unknown joints, of the wrong size, non-finite
or stamped before the newest one are refused, counted and never applied; the
counts go out on /diagnostics every second.

Services: ``~/start`` (std_srvs/Trigger) begins the run once the start point is
known; ``~/resume`` continues from a hold; ``~/timing`` returns the timing
figures as JSON in the message.
With ``initial_state: reference`` the start point is the first sample of
/exo/reference.

Run: ``python -m exo_plant.node --ros-args --params-file config/exo_defaults.yaml``.
"""
from __future__ import annotations

import json
import math
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from exo_common.cdr import JointStateEncoder
from exo_common.guard import MessageGuard
from exo_common.ros import (
    CLOCK_QOS,
    COMMAND_QOS,
    REFERENCE_QOS,
    REPORT_QOS,
    STATE_QOS,
    HotPath,
    StopNode,
    declare_from_specs,
    hot_publisher,
    input_status,
    run_node,
    set_stamp,
)
from exo_common.stamps import dt_to_ns
from exo_trajectory.messages import ReferenceReader

from .params import PLANT_NODE_PARAM_SPECS
from .simulator import JOINTS, PlantConfig, PlantSimulator, StateDivergedError
from .timing import TickSchedule, TimingStats
from .watchdog import CommandWatchdog

# realtime: a plant this far behind its schedule (a stopped or starved process) ends the
# run instead of publishing the whole gap in one burst
MAX_LAG_S = 1.0


class PlantNode(Node):
    def __init__(self, **kwargs):
        super().__init__("exo_plant", **kwargs)
        self.lock = threading.Lock()
        self._hold_index = -1
        values = declare_from_specs(self, PLANT_NODE_PARAM_SPECS, self._on_parameter)
        core = {spec.name for spec in PlantConfig.SPECS}
        self.config = PlantConfig.from_params({k: v for k, v in values.items() if k in core})
        self.mode = values["mode"]
        self.dt_ns = dt_to_ns(self.config.dt)
        self.samples = int(round(values["duration"] / self.config.dt))
        self.clock_every = max(1, int(round(values["clock_period"] / self.config.dt)))
        self.resend_period = values["lockstep.resend_period"]
        self.command_timeout = values["lockstep.command_timeout"]
        self.watchdog = CommandWatchdog(values["command_timeout"], self.config.dt)
        self.guard = MessageGuard(self.dt_ns, need_position=False, need_effort=True)
        self._last_command_time = 0.0
        self.sim = PlantSimulator.from_config(self.config)
        self._on_parameter("lockstep.hold_at", values["lockstep.hold_at"])
        self.held = False

        self.start_point = None
        self.references = ReferenceReader(self.dt_ns, self.get_logger())
        if self.config.initial_state == "explicit":
            self.start_point = (self.config.initial_position, self.config.initial_velocity)
            self._reference_sub = None
        else:
            self._reference_sub = self.create_subscription(
                JointTrajectory, "/exo/reference", self._on_reference, REFERENCE_QOS)

        self.state_pub = hot_publisher(self, JointState, "/joint_states", STATE_QOS)
        self.clock_pub = self.create_publisher(Clock, "/clock", CLOCK_QOS)
        self.hot_path = HotPath(self)
        self.hot_path.subscribe(JointState, "/joint_command", self._on_command, COMMAND_QOS)
        self.create_service(Trigger, "~/start", self._on_start)
        self.create_service(Trigger, "~/resume", self._on_resume)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", REPORT_QOS)
        self.create_timer(1.0, self._on_diagnostics_timer,
                          clock=RosClock(clock_type=ClockType.STEADY_TIME))
        self.create_service(Trigger, "~/timing", self._on_timing)

        self._encoder = JointStateEncoder(JOINTS)
        self._clock_msg = Clock()
        self.applied = (0.0, 0.0)
        self.running = False
        self.finished = False
        self.timing = TimingStats(self.samples)
        self._last_publish = 0.0
        self._waiting_since = 0.0
        self._latest_command = (-1, 0.0, 0.0)  # (sample index, hip, knee)
        self._timer = None
        self._schedule: TickSchedule | None = None
        self._timer_origin = 0.0
        self._torque_off = False

    def _on_parameter(self, name: str, value) -> None:
        if name == "lockstep.command_timeout":
            self.command_timeout = value
        elif name == "command_timeout":
            self.watchdog.timeout = value
        elif name == "lockstep.resend_period":
            self.resend_period = value
        elif name == "lockstep.hold_at":
            with self.lock:
                self._hold_index = (-1 if value < 0.0
                                    else math.ceil(value / self.config.dt - 1e-9))

    # -- start ---------------------------------------------------------------
    def _on_reference(self, msg: JointTrajectory) -> None:
        if self.start_point is not None:
            return
        chunk = self.references.read(msg)
        if chunk is None or chunk[0] != 0 or not chunk[1]:
            return
        first = chunk[1][0]
        self.start_point = ((first[0], first[3]), (0.0, 0.0))

    def _on_start(self, _request, response):
        with self.lock:
            return self._start(response)

    def _start(self, response):
        if self.running:
            # a repeated request (the caller did not get the first reply) is not an error
            response.success, response.message = True, "already running"
        elif self.finished:
            response.success, response.message = False, "the run has ended"
        elif self.start_point is None:
            response.success = False
            response.message = ("waiting for the first /exo/reference sample "
                                "(initial_state: reference)")
        else:
            self.sim.reset(*self.start_point)
            if self._reference_sub is not None:
                self.destroy_subscription(self._reference_sub)
                self._reference_sub = None
            self.running = True
            self._publish_state()
            if self.mode == "realtime":
                # rcl's timer fires at multiples of dt after its creation: the schedule
                # takes that phase, so a wake-up never comes a moment before its sample
                self._timer_origin = time.perf_counter()
                self._timer = self.hot_path.timer(self.config.dt, self._tick)
            else:
                self._timer = self.create_timer(min(self.resend_period, 0.05), self._watch)
            response.success, response.message = True, f"{self.mode} run of {self.samples} samples"
        return response

    # -- publishing ----------------------------------------------------------
    def _publish_state(self) -> None:
        sim = self.sim
        sec, nanosec = divmod(sim.k * self.dt_ns, 1_000_000_000)
        self.state_pub.publish(self._encoder.encode(
            sec, nanosec, (sim.q1, sim.q2), (sim.dq1, sim.dq2), self.applied))
        now = time.perf_counter()
        self._last_publish = self._waiting_since = now
        self.timing.published(sim.k, now)
        if sim.k % self.clock_every == 0 or sim.k == self.samples - 1:
            self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = sec, nanosec
            self.clock_pub.publish(self._clock_msg)

    def _advance(self, tau1: float, tau2: float) -> None:
        try:
            self.sim.step(tau1, tau2)
        except StateDivergedError as err:
            self._finish()
            raise StopNode(1, f"{err}; ending the run") from None
        self.applied = (tau1, tau2)
        if self.sim.k >= self.samples:
            self._finish()
        elif self.sim.k == self._hold_index and self.mode == "lockstep":
            self.held = True
            self._hold_index = -1
            sec, nanosec = divmod(self.sim.k * self.dt_ns, 1_000_000_000)
            self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = sec, nanosec
            self.clock_pub.publish(self._clock_msg)  # tells the orchestrator where it holds
        else:
            self._publish_state()

    def _on_resume(self, _request, response):
        with self.lock:
            if not self.held:
                response.success, response.message = False, "not holding"
            else:
                self.held = False
                self._publish_state()
                response.success = True
                response.message = f"resumed at sample {self.sim.k}"
        return response

    def _finish(self) -> None:
        self.running = False
        self.finished = True
        if self._timer is not None:
            # cancel, not destroy: the timer may belong to the other thread's wait set;
            # the node destroys it at shutdown
            self._timer.cancel()
            if self._timer in self.hot_path.timers:
                self.hot_path.cancel_timer(self._timer)
            self._timer = None

    # -- commands ------------------------------------------------------------
    def _on_command(self, data: bytes) -> None:
        with self.lock:
            self._command(data)

    def _command(self, data: bytes) -> None:
        if not self.running:
            return
        command = self.guard.read(data)
        if command is None:
            return  # refused and counted; never applied
        index, _position, _velocity, (tau1, tau2) = command
        if index > self.sim.k:
            self.guard.refuse("stamp_ahead")  # answers a sample not published yet
            return
        if self.mode == "lockstep":
            if index == self.sim.k:
                self._advance(tau1, tau2)
            elif index < self.sim.k - 1:  # older than a repeated answer to a resent sample
                self.guard.refuse("stamp_backwards")
            return
        now = time.perf_counter()
        self.timing.command(index, now, current=self.sim.k)
        if index > self._latest_command[0]:
            self._latest_command = (index, tau1, tau2)
            self._last_command_time = now
        else:
            self.guard.refuse("stamp_backwards")

    def _watch(self) -> None:
        """Lockstep: publish the waiting sample again; give up after the timeout."""
        with self.lock:
            self._resend_or_give_up()

    def _resend_or_give_up(self) -> None:
        if not self.running or self.held:
            return
        now = time.perf_counter()
        if now - self._waiting_since > self.command_timeout:
            self._finish()
            raise StopNode(1, f"no /joint_command for sample {self.sim.k} (t = "
                              f"{self.sim.time:.3f} s) within lockstep.command_timeout = "
                              f"{self.command_timeout:g} s; ending the run")
        if now - self._last_publish > self.resend_period:
            waiting = self._waiting_since
            self._publish_state()
            self._waiting_since = waiting

    def _tick(self) -> None:
        """Realtime: integrate every sample that is due, the latest command held, and publish."""
        with self.lock:
            now = time.perf_counter()
            if self._schedule is None:
                # the wait loop may take up the new timer several periods after ~/start
                self._schedule = TickSchedule.for_timer(self._timer_origin, now, self.config.dt)
                self._last_command_time = now
            due = self._schedule.due(now)
            behind = (due - self.sim.k) * self.config.dt
            if behind > MAX_LAG_S:
                self._finish()
                raise StopNode(1, f"the plant fell {behind:.3f} s behind its realtime schedule "
                                  f"at t = {self.sim.time:.3f} s (more than {MAX_LAG_S:g} s: "
                                  "was the process stopped?); ending the run")
            while self.running and self.sim.k < due:
                self._realtime_step(now)

    def _realtime_step(self, now: float) -> None:
        expected = self.sim.k  # the command that answers the sample published last
        index, tau1, tau2 = self._latest_command
        deadline = self._schedule.deadline(expected + 1)
        self.timing.tick(now, deadline, fresh=index == expected)
        why = self.watchdog.verdict(deadline, self._last_command_time, expected, index)
        torque_off = why is not None
        if torque_off:
            tau1 = tau2 = 0.0
            self.timing.watchdog_ticks += 1
        if torque_off != self._torque_off:  # logged on a change only, never per tick
            self._torque_off = torque_off
            if torque_off:
                why = (f"no /joint_command for {deadline - self._last_command_time:.3f} s"
                       if why == "silent" else
                       f"the newest /joint_command answers sample {index}")
                self.get_logger().warning(
                    f"safe torque off at sample {expected + 1} (t = {self.sim.time:.3f} s): "
                    f"{why}; command_timeout = {self.watchdog.timeout:g} s")
            else:
                self.get_logger().info(f"fresh /joint_command at t = {self.sim.time:.3f} s: "
                                       "torque restored")
        self._advance(tau1, tau2)

    def _on_diagnostics_timer(self) -> None:
        with self.lock:
            report = DiagnosticArray(status=[input_status(
                "exo_plant", self.guard, {"watchdog_ticks": self.timing.watchdog_ticks,
                                          "sample": self.sim.k,
                                          "refused_reference": self.references.refused})])
            set_stamp(report.header.stamp, self.sim.k, self.dt_ns)
        self.diagnostics_pub.publish(report)

    def _on_timing(self, _request, response):
        response.success = True
        response.message = json.dumps(dict(
            self.timing.summary(self.mode, self.config.dt),
            refused_messages=dict(self.guard.refused), accepted_messages=self.guard.accepted))
        return response


def main(args=None) -> int:
    return run_node(PlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
