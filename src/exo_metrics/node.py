"""ROS 2 node ``exo_metrics``: the paper's indices, live, from /joint_states alone.

Every /joint_states sample carries the applied torque (effort), so with the
reference from /exo/reference the node needs no other stream. Samples are
taken in order of their stamps; repeated samples are ignored and gaps counted.

Publishes the running indices on /exo/metrics (diagnostic_msgs/DiagnosticArray,
one status per joint) every ``publish_period`` of sample time. The service
``~/indices`` (std_srvs/Trigger) returns them as JSON in the message:
``{"samples", "first_sample", "lost_samples", "joints": {...}}``.
"""
from __future__ import annotations

import json
import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from exo_common import ros
from exo_common.guard import MessageGuard
from exo_common.stamps import dt_to_ns
from exo_trajectory.messages import ReferenceReader

from .accumulator import INDICES, JOINTS
from .params import METRICS_PARAM_SPECS
from .stream import MetricsStream, take_state_message


class MetricsNode(Node):
    def __init__(self, **kwargs):
        super().__init__("exo_metrics", **kwargs)
        values = ros.declare_from_specs(self, METRICS_PARAM_SPECS, self._on_parameter)
        self.dt = values["dt"]
        self.dt_ns = dt_to_ns(self.dt)
        self.publish_every = max(1, int(round(values["publish_period"] / self.dt)))
        self.stream = MetricsStream(self.dt, self._on_sample)
        self.guard = MessageGuard(self.dt_ns, need_position=True, need_effort=True)
        self.references = ReferenceReader(self.dt_ns, self.get_logger())
        self.metrics_pub = self.create_publisher(DiagnosticArray, "/exo/metrics", ros.REPORT_QOS)
        self.lock = threading.Lock()
        self.hot_path = ros.HotPath(self, poll_period=0.01)  # off the critical path: batch
        self.hot_path.subscribe(JointTrajectory, "/exo/reference", self._on_reference,
                                ros.REFERENCE_QOS)
        self.hot_path.subscribe(JointState, "/joint_states", self._on_state, ros.STATE_QOS)
        self.create_service(Trigger, "~/indices", self._on_indices)
        self.diagnostics_pub = ros.diagnostics_publisher(self, self._on_diagnostics_timer)

    def _on_parameter(self, name: str, value) -> None:
        if name == "publish_period":
            self.publish_every = max(1, int(round(value / self.dt)))

    def _on_reference(self, data: bytes) -> None:
        chunk = self.references.read(data)
        if chunk is not None:
            with self.lock:
                self.stream.add_reference(*chunk)

    def _on_state(self, data: bytes) -> None:
        with self.lock:
            take_state_message(self.stream, self.guard, data)

    def _on_diagnostics_timer(self) -> None:
        with self.lock:
            stream = self.stream
            report = DiagnosticArray(status=[ros.input_status(
                "exo_metrics", self.guard,
                {"samples": stream.accumulator.samples, "lost_samples": stream.lost_samples,
                 "refused_reference": self.references.refused})])
            ros.set_stamp(report.header.stamp, max(stream.last_sample, 0), self.dt_ns)
        self.diagnostics_pub.publish(report)

    def _on_sample(self, index: int) -> None:
        if index % self.publish_every:
            return
        accumulator = self.stream.accumulator
        result = accumulator.result()
        report = DiagnosticArray()
        ros.set_stamp(report.header.stamp, index, self.dt_ns)
        report.status = [
            DiagnosticStatus(level=DiagnosticStatus.OK, name=f"exo_metrics: {joint}",
                             hardware_id="exo_metrics", message=f"{accumulator.samples} samples",
                             values=[KeyValue(key=k, value=repr(result[joint][k]))
                                     for k in INDICES])
            for joint in JOINTS]
        self.metrics_pub.publish(report)

    def _on_indices(self, _request, response):
        with self.lock:
            summary = dict(self.stream.summary(), refused_messages=dict(self.guard.refused))
        response.success = True
        response.message = json.dumps(summary)
        return response


def main(args=None) -> int:
    return ros.run_node(MetricsNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
