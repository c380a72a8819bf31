"""ROS 2 node ``exo_trajectory``: the reference on /exo/reference, sent ahead in chunks.

Publishes trajectory_msgs/JointTrajectory (joints hip, knee). Each message holds
``chunk_duration`` of consecutive samples: header.stamp is the first sample's
time and point i is at header.stamp + time_from_start = (k0 + i) dt, with
positions, velocities and accelerations. The reference does not depend on the
plant, so it runs up to ``lookahead`` ahead of the plant's /clock; the topic is
transient-local, so late subscribers get what was sent.

At start the profile is checked against the joint limits for the whole
duration; each violation is logged as a warning, or, with ``limits.enforce``,
the node refuses to start (exit status 2).
"""
from __future__ import annotations

from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import JointTrajectory

from exo_common import ros
from exo_common.stamps import dt_to_ns

from .limits import check_limits
from .messages import reference_message
from .params import TRAJECTORY_NODE_PARAM_SPECS, TrajectoryConfig


class TrajectoryNode(Node):
    def __init__(self, **kwargs):
        super().__init__("exo_trajectory", **kwargs)
        values = ros.declare_from_specs(self, TRAJECTORY_NODE_PARAM_SPECS)
        self.config = TrajectoryConfig.from_node_parameters(values)
        self.dt = values["dt"]
        self.dt_ns = dt_to_ns(self.dt)
        self.samples = int(round(self.config.duration / self.dt))
        self.chunk = max(1, int(round(values["chunk_duration"] / self.dt)))
        self.lookahead = max(self.chunk, int(round(values["lookahead"] / self.dt)))
        self.profile = self.config.make_profile()

        violations = check_limits(self.profile, self.config.limits, self.config.duration,
                                  self.dt)
        if violations and self.config.enforce_limits:
            raise ros.StartRefused(f"{self.get_name()}: profile {self.config.profile_name!r} "
                               f"leaves the enforced limits: {violations[0].describe()}"
                               + (f" (and {len(violations) - 1} more)"
                                  if len(violations) > 1 else ""))
        for violation in violations:
            self.get_logger().warning(f"reference leaves a limit: {violation.describe()}")

        self.publisher = self.create_publisher(JointTrajectory, "/exo/reference", ros.REFERENCE_QOS)
        self.create_subscription(Clock, "/clock", self._on_clock, ros.PACING_QOS)
        self.sent = 0  # samples published so far
        self._send_until(0)

    def _send_until(self, progress: int) -> None:
        while self.sent < self.samples and self.sent < progress + self.lookahead:
            count = min(self.chunk, self.samples - self.sent)
            self.publisher.publish(reference_message(self.profile, self.sent, count, self.dt,
                                                     self.dt_ns))
            self.sent += count

    def _on_clock(self, msg: Clock) -> None:
        t = msg.clock
        self._send_until((t.sec * 1_000_000_000 + t.nanosec) // self.dt_ns)


def main(args=None) -> int:
    return ros.run_node(TrajectoryNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
