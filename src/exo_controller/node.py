"""ROS 2 node ``exo_controller``: the ESOs under a switchable law, on /joint_command.

Subscribes /joint_states and /exo/reference; for every new state sample k it
publishes /joint_command (sensor_msgs/JointState, effort = torque [hip, knee])
stamped with that sample's stamp, as soon as the reference for sample k is
there; with ``command_interface: forward_effort`` it publishes the torque as
std_msgs/Float64MultiArray on ``forward_effort.topic`` instead, for a ros2_control
robot's JointGroupEffortController, the stamp in its layout (docs/ros2_control.md).
A repeated sample (the plant asking again in lockstep) is answered with the same
command again; these rules, the safety latch's and the switch's are
exo_controller.answer's.

``controller_type`` (pd_adrc | sm_adrc | st_adrc | computed_torque | pid) can be set at
run time through the standard parameter services (``ros2 param set /exo_controller
controller_type sm_adrc``); the law changes at the next sample with the observers kept,
the torque blends into the new law's over ``switch.blend_time``, and the switch (time,
the torque step the switch itself caused) is reported on /diagnostics. With
``publish_observer`` the ESO state goes out on /exo/eso with every command
(JointState per joint: position z1, velocity z2, effort z3 = the estimated
lumped disturbance f in rad/s^2). Gains other than the
structural ones (``b0_mode``, ``eso.discretization``, ``torque_limit``, the nominal model
and its mismatch, dt) can be changed the same way, by parameter name (``pid.ki``). A
refused value leaves the running law untouched; each refusal is logged, reported on
/diagnostics with its reason and counted in ``~/status`` (``refused_changes``).
A /joint_states sample without velocities has its speeds estimated from the positions
(exo_controller.safety.PositionDifference) for the safety monitor's speed limit, counted
in ``~/status`` (``velocity_estimated_samples``).
``~/status`` (std_srvs/Trigger) returns the law, the samples answered and the
saturated samples per joint and the reference samples it holds as JSON. A computation
that fails (a diverged observer or law: exo_controller.answer's FAILED) ends the node
with status 1 and its reason; the plant's watchdog then takes the torque off.
"""
from __future__ import annotations

import json
import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from exo_common import ros
from exo_common.cdr import EffortCommandEncoder, JointStateEncoder
from exo_common.commands import command_topic
from exo_common.guard import MessageGuard
from exo_common.stamps import JOINTS, dt_to_ns
from exo_trajectory.buffer import ReferenceBuffer
from exo_trajectory.messages import ReferenceReader
from exo_trajectory.params import limits_from_params

from . import answer
from .adrc import AdrcController, ControllerConfig
from .answer import AnswerRules
from .params import CONTROLLER_NODE_PARAM_SPECS
from .safety import PositionDifference, SafetyMonitor, speed_window


class ControllerNode(Node):
    def __init__(self, **kwargs):
        super().__init__("exo_controller", **kwargs)
        self.refused_changes = 0  # run-time parameter changes refused
        self.last_refusal = ""
        values = ros.declare_from_specs(self, CONTROLLER_NODE_PARAM_SPECS, self._on_parameter,
                                        self._on_refused)
        self.config = ControllerConfig.from_node_parameters(values)
        self.controller = AdrcController.from_config(self.config)
        self.dt = self.config.dt
        self.dt_ns = dt_to_ns(self.dt)
        self.reference = ReferenceBuffer()
        self.guard = MessageGuard(self.dt_ns, need_position=True, need_effort=True)
        self.references = ReferenceReader(self.dt_ns, self.get_logger())
        limits, enforce = limits_from_params(values)
        self.safety = SafetyMonitor(limits, enforce)
        self.speeds = PositionDifference(speed_window(self.dt, limits.velocity_max), self.dt)
        self.rules = AnswerRules(self.controller, self.safety, self.dt)
        self._waiting = None  # newest state sample whose reference has not arrived
        self._encoder = JointStateEncoder(JOINTS)
        forward_effort = values["command_interface"] == "forward_effort"
        # either encoder's encode(sec, nanosec, effort=torque) gives the command's bytes
        self._command_encoder = EffortCommandEncoder(JOINTS) if forward_effort else self._encoder
        self._command = b""
        self.answered = 0  # samples answered (each once; repeats not counted)
        self.observed = 0  # samples whose observer state went out on /exo/eso
        self.command_pub = ros.hot_publisher(
            self, Float64MultiArray if forward_effort else JointState, command_topic(values),
            ros.COMMAND_QOS)
        self.observer_pub = (ros.hot_publisher(self, JointState, "/exo/eso", ros.COMMAND_QOS)
                             if values["publish_observer"] else None)
        self.diagnostics_pub = ros.diagnostics_publisher(self, self._on_diagnostics_timer)
        self.lock = threading.Lock()
        self.create_service(Trigger, "~/status", self._on_status)
        self.hot_path = ros.HotPath(self)
        self.hot_path.subscribe(JointTrajectory, "/exo/reference", self._on_reference,
                                ros.REFERENCE_QOS)
        self.hot_path.subscribe(JointState, "/joint_states", self._on_state, ros.STATE_QOS)

    # -- parameters ----------------------------------------------------------
    def _on_parameter(self, name: str, value) -> None:
        """Run-time change (already range-checked); raise ParameterError to refuse."""
        with self.lock:
            if name == "controller_type":
                self.rules.switch_at_next_sample(value)
            else:
                self.controller.retune(name, value)

    def _on_refused(self, reason: str) -> None:
        """A run-time change refused: one line in the log and on /diagnostics, counted."""
        with self.lock:
            self.refused_changes += 1
            self.last_refusal = reason
        self.get_logger().warning(f"parameter change refused: {reason}")
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN, name="exo_controller: parameters",
            hardware_id="exo_controller", message=f"change refused: {reason}",
            values=[KeyValue(key="refused_changes", value=str(self.refused_changes))])
        report = DiagnosticArray(status=[status])
        ros.set_stamp(report.header.stamp, max(self.rules.last_index, 0), self.dt_ns)
        self.diagnostics_pub.publish(report)

    # -- data ----------------------------------------------------------------
    def _on_reference(self, data: bytes) -> None:
        chunk = self.references.read(data)
        if chunk is None:
            return
        self.reference.add(*chunk)
        if self._waiting is not None:
            waiting, self._waiting = self._waiting, None
            with self.lock:
                self._answer(waiting)  # the same thread: the hot path serves both

    def _on_state(self, data: bytes) -> None:
        with self.lock:
            sample = self.guard.read(data)
            if sample is not None:
                self._answer(sample)

    def _answer(self, sample) -> None:
        index, position, velocity, effort = sample
        # a driver that sends no velocity: its speeds from the positions, for the speed limit
        v1, v2 = (velocity if len(velocity) == 2
                  else self.speeds.speeds(index, position[0], position[1]))
        rules = self.rules
        code = rules.answer(index, position[0], position[1], v1, v2,
                            self.reference.get(index), effort)
        if code < answer.FAILED:
            if code == answer.REPEAT:
                self.command_pub.publish(self._command)  # the plant asks again
            elif code == answer.BACKWARDS:
                self.guard.refuse("stamp_backwards")
            else:
                self._waiting = sample
            return
        self.reference.discard_before(index)  # never asked for again, whatever follows
        if code == answer.FAILED:  # a diverged observer or law: the run ends, naming it
            raise ros.StopNode(1, f"sample {index} (t = {index * self.dt:.3f} s): "
                                  f"{type(rules.error).__name__}: {rules.error}")
        sec, nanosec = divmod(index * self.dt_ns, 1_000_000_000)
        self._command = self._command_encoder.encode(sec, nanosec, effort=rules.torque)
        self.command_pub.publish(self._command)
        self.answered += 1
        if code == answer.FAULTED:  # safe torque off from here on, latched
            self.get_logger().error(f"safety fault at t = {self.safety.fault_time:.3f} s: "
                                    f"{self.safety.fault}; commanding zero torque")
            self._publish_diagnostics()
        elif code != answer.SAFE_OFF and self.observer_pub is not None:
            hip, knee = self.controller.observers
            self.observer_pub.publish(self._encoder.encode(
                sec, nanosec, (hip.z1, knee.z1), (hip.z2, knee.z2), (hip.z3, knee.z3)))
            self.observed += 1
        if code == answer.SWITCHED:
            self._report_switch(index, rules.torque_step)

    def _publish_diagnostics(self) -> None:
        safety = DiagnosticStatus(
            level=DiagnosticStatus.ERROR if self.safety.fault else DiagnosticStatus.OK,
            name="exo_controller: safety", hardware_id="exo_controller",
            message=(f"fault at t = {self.safety.fault_time:.3f} s: {self.safety.fault}; "
                     "zero torque" if self.safety.fault else
                     "limits enforced" if self.safety.enforce else "limits not enforced"),
            values=[KeyValue(key="fault", value=self.safety.fault or "")])
        report = DiagnosticArray(status=[
            ros.input_status("exo_controller", self.guard,
                             {"refused_reference": self.references.refused}), safety])
        ros.set_stamp(report.header.stamp, max(self.rules.last_index, 0), self.dt_ns)
        self.diagnostics_pub.publish(report)

    def _on_diagnostics_timer(self) -> None:
        with self.lock:
            self._publish_diagnostics()

    def _on_status(self, _request, response):
        with self.lock:
            hip, knee = self.controller.saturated_ticks
            status = {"controller_type": self.controller.controller_type,
                      "answered_samples": self.answered,
                      "observed_samples": self.observed,
                      "saturated_ticks": {"hip": hip, "knee": knee},
                      "safety_fault": ({"time": self.safety.fault_time,
                                        "reason": self.safety.fault}
                                       if self.safety.fault else None),
                      "refused_messages": dict(self.guard.refused),
                      "refused_changes": {"count": self.refused_changes,
                                          "last_reason": self.last_refusal or None},
                      "velocity_estimated_samples": self.speeds.estimated,
                      "refused_references": self.references.refused,
                      "reference_samples_held": len(self.reference)}
        response.success, response.message = True, json.dumps(status)
        return response

    def _report_switch(self, index: int, step: tuple[float, float]) -> None:
        law = self.controller.controller_type
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK, name="exo_controller: controller_type",
            hardware_id="exo_controller",
            message=f"switched to {law} at t = {index * self.dt:.3f} s",
            values=[KeyValue(key="controller_type", value=law),
                    KeyValue(key="time", value=repr(index * self.dt)),
                    KeyValue(key="torque_step_hip", value=repr(step[0])),
                    KeyValue(key="torque_step_knee", value=repr(step[1]))])
        report = DiagnosticArray(status=[status])
        ros.set_stamp(report.header.stamp, index, self.dt_ns)
        self.diagnostics_pub.publish(report)


def main(args=None) -> int:
    return ros.run_node(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
