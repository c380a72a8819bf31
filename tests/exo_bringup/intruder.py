"""An rclpy process that tries to join a run (tests/exo_bringup/test_network.py): it
subscribes to the graph's topics and offers a /joint_command writer, all with the graph's
QoS, for SECONDS, then prints as JSON the /joint_states samples it received, the readers its
writer matched, the writers its readers matched and the nodes it discovered. It never
publishes."""
import json
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from exo_common.ros import COMMAND_QOS, REFERENCE_QOS, REPORT_QOS, STATE_QOS

if __name__ == "__main__":
    seconds = float(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node("intruder")
    received = [0]

    def count(_msg):
        received[0] += 1

    readers = [node.create_subscription(JointState, "/joint_states", count, STATE_QOS),
               node.create_subscription(JointTrajectory, "/exo/reference", lambda _m: None,
                                        REFERENCE_QOS),
               node.create_subscription(DiagnosticArray, "/diagnostics", lambda _m: None,
                                        REPORT_QOS)]
    writer = node.create_publisher(JointState, "/joint_command", COMMAND_QOS)
    matched_readers = matched_writers = 0
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        matched_readers = max(matched_readers, writer.get_subscription_count())
        matched_writers = max(matched_writers,
                              sum(reader.get_publisher_count() for reader in readers))
    nodes = sorted(name for name, _namespace in node.get_node_names_and_namespaces()
                   if name != "intruder")
    print(json.dumps({"joint_states": received[0], "command_readers": matched_readers,
                      "writers": matched_writers, "nodes": nodes}))
