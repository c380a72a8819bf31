"""HotPath in-process: a handler's exception ends spin; a stop request ends it too."""
import contextlib
import threading
import time

import pytest
import rclpy
from sensor_msgs.msg import JointState

from exo_common.ros import STATE_QOS, HotPath
from tests.rosutil import state_message

pytestmark = pytest.mark.ros


@contextlib.contextmanager
def _deadline(stop, seconds=10.0):
    """``stop`` set after ``seconds`` if nothing else has set it: a test cannot hang."""
    timer = threading.Timer(seconds, stop.set)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


def _hot_path_with_a_publisher(graph, handler):
    node = graph.add(rclpy.create_node("served", context=graph.context), serve_hot_path=False)
    hot_path = HotPath(node)
    hot_path.subscribe(JointState, "/joint_states", handler, STATE_QOS)
    states = graph.node("tester").create_publisher(JointState, "/joint_states", STATE_QOS)
    assert graph.spin_until(lambda: states.get_subscription_count() > 0)
    return hot_path, states


def test_a_failing_handler_ends_spin_with_its_exception(graph):
    seen = []

    def handler(data):
        seen.append(data)
        raise RuntimeError("bad message")

    hot_path, states = _hot_path_with_a_publisher(graph, handler)
    states.publish(state_message(0, (0.0, 0.0)))
    states.publish(state_message(1, (0.0, 0.0)))
    stop = threading.Event()
    with _deadline(stop), pytest.raises(RuntimeError, match="bad message"):
        hot_path.spin(stop)
    assert len(seen) == 1  # the second message is not served after the failure


def test_spin_returns_once_stop_is_set(graph):
    hot_path, _ = _hot_path_with_a_publisher(graph, lambda data: None)
    stop = threading.Event()
    asked = threading.Timer(0.2, stop.set)
    asked.start()
    # if the request were ignored, shutting the context down would end the loop instead
    guard = threading.Timer(10.0, graph.context.try_shutdown)
    guard.daemon = True
    guard.start()
    hot_path.spin(stop)
    guard.cancel()
    assert graph.context.ok()  # it returned on the request, not on the guard's shutdown


def test_a_message_ready_with_a_timer_is_served_before_the_timer(graph):
    """A command that came with the plant's tick is the one that tick applies."""
    served = []
    stop = threading.Event()
    hot_path, states = _hot_path_with_a_publisher(graph, lambda data: served.append("message"))

    def tick():
        served.append("timer")
        stop.set()

    hot_path.timer(0.2, tick)
    states.publish(state_message(0, (0.0, 0.0)))
    time.sleep(0.5)  # the message is queued and the timer is due: one wake-up has both
    with _deadline(stop):
        hot_path.spin(stop)
    assert served == ["message", "timer"]
