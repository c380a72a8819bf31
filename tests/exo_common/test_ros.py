"""exo_common.ros without a ROS context: how the HotPath reports a failing handler."""
from types import SimpleNamespace

from exo_common.ros import HotPath


class _Node:
    """What HotPath._call uses of a node: its context and its logger."""

    def __init__(self):
        self.context = SimpleNamespace(ok=lambda: True)
        self.errors = []

    def get_logger(self):
        return SimpleNamespace(error=lambda message, **_throttle: self.errors.append(message))


def test_a_failing_handler_is_counted_and_its_first_error_logged_with_the_traceback():
    node = _Node()
    hot_path = HotPath(node)

    def broken_handler(_data):
        raise KeyError("hip")

    hot_path._call(broken_handler, b"")
    hot_path._call(broken_handler, b"")
    first, second = node.errors
    assert first.startswith("callback failed: KeyError('hip')\nTraceback (most recent call last)")
    assert "in broken_handler" in first
    assert second == "callback failed: KeyError('hip')"
    assert hot_path.handler_errors == 2
