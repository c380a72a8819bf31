"""HotPath in-process: a handler that raises is counted and the node goes on."""
import pytest
from sensor_msgs.msg import JointState

from exo_common.ros import STATE_QOS, HotPath
from tests.rosutil import state_message

pytestmark = pytest.mark.ros


def test_a_failing_handler_is_logged_and_the_node_goes_on(graph):
    node = graph.node("failing")
    node.hot_path = HotPath(node)
    seen = []

    def handler(data):
        seen.append(data)
        if len(seen) == 1:
            raise RuntimeError("bad message")

    node.hot_path.subscribe(JointState, "/joint_states", handler, STATE_QOS)
    test = graph.node("tester")
    states = test.create_publisher(JointState, "/joint_states", STATE_QOS)
    graph.spin_until(lambda: states.get_subscription_count() > 0)
    states.publish(state_message(0, (0.0, 0.0)))
    states.publish(state_message(1, (0.0, 0.0)))
    assert graph.spin_until(lambda: len(seen) == 2)
    assert node.hot_path.handler_errors == 1
