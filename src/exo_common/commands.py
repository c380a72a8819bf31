"""How the controller's torque reaches the plant: ``command_interface``, given to both.

``joint_command``: sensor_msgs/JointState on /joint_command (effort = torque, stamped with
the /joint_states sample it answers). ``forward_effort``: std_msgs/Float64MultiArray on
``forward_effort.topic``, data = torque in joint order, as ros2_controllers'
JointGroupEffortController takes it, so the controller can drive a ros2_control robot
unchanged; the answered sample's stamp rides in the layout (exo_common.cdr,
docs/ros2_control.md).
"""
from __future__ import annotations

from .params import ParamSpec

JOINT_COMMAND_TOPIC = "/joint_command"
COMMAND_INTERFACES = ("joint_command", "forward_effort")
# an absolute ROS 2 topic name: tokens of letters, digits and single inner underscores
TOPIC_PATTERN = r"(/[A-Za-z][A-Za-z0-9]*(_[A-Za-z0-9]+)*)+"
# the graph's own topics, each of one type: an effort topic there would clash with it
GRAPH_TOPICS = ("/joint_states", JOINT_COMMAND_TOPIC, "/exo/reference", "/exo/metrics",
                "/exo/eso", "/clock", "/diagnostics", "/robot_description", "/tf")

COMMAND_INTERFACE_SPECS = (
    ParamSpec("command_interface", "string", "joint_command",
              "joint_command: sensor_msgs/JointState on /joint_command; forward_effort: "
              "std_msgs/Float64MultiArray in joint order on forward_effort.topic, as "
              "ros2_controllers' JointGroupEffortController expects (the same value for "
              "exo_controller and exo_plant)", choices=COMMAND_INTERFACES, read_only=True),
    ParamSpec("forward_effort.topic", "string", "/effort_controller/commands",
              "forward_effort: the topic of the effort commands (a JointGroupEffortController "
              "named effort_controller listens on /effort_controller/commands)",
              pattern=TOPIC_PATTERN, excluded=GRAPH_TOPICS, read_only=True),
)


def command_topic(values: dict) -> str:
    """The topic the torque goes out on, from a node's resolved parameters."""
    if values["command_interface"] == "forward_effort":
        return values["forward_effort.topic"]
    return JOINT_COMMAND_TOPIC
