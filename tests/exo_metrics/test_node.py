"""The metrics node in-process: the indices from /joint_states and /exo/reference alone."""
import json
import math

import pytest
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from exo_common.ros import REFERENCE_QOS, STATE_QOS
from exo_metrics.accumulator import MetricsAccumulator
from exo_metrics.node import MetricsNode
from exo_trajectory.messages import reference_message
from exo_trajectory.profiles import CgaPaper
from tests.rosutil import DT_NS, call_trigger, state_message

pytestmark = pytest.mark.ros

PROFILE = CgaPaper()


def test_metrics_node_accumulates_states_against_the_reference(graph):
    metrics = graph.add(MetricsNode(context=graph.context))
    test = graph.node("tester")
    states = test.create_publisher(JointState, "/joint_states", STATE_QOS)
    reference = test.create_publisher(JointTrajectory, "/exo/reference", REFERENCE_QOS)
    graph.spin_until(lambda: states.get_subscription_count() > 0)
    expected = MetricsAccumulator(0.001)
    for k in range(20):
        q, u = (0.5 + 0.001 * k, -0.1), (math.sin(k), 2.0)
        states.publish(state_message(k, q, u))
        ref = PROFILE.sample(k * 0.001)
        expected.update(ref[0] - q[0], ref[3] - q[1], *u)
    states.publish(state_message(19, (9.0, 9.0)))  # a repeat is ignored
    reference.publish(reference_message(PROFILE, 0, 30, 0.001, DT_NS))
    assert graph.spin_until(lambda: metrics.stream.accumulator.samples == 20)
    reply = json.loads(call_trigger(graph, test, "/exo_metrics/indices").message)
    assert reply["samples"] == 20 and reply["lost_samples"] == 0
    assert reply["joints"] == expected.result()
