"""A node for run_node's tests: ``python -m tests.exo_common.stopping_node MODE``.

Its hot path has a 10 ms timer; it prints "ticking" at the first tick and, at its way
out, "safe_stop: REASON" (on stdout, flushed). MODE ``raise`` fails the third tick with
RuntimeError, ``stop_node`` raises StopNode(3, ...) there, ``run`` ticks until stopped.
"""
import sys

from rclpy.node import Node

from exo_common.ros import HotPath, StopNode, run_node


class StoppingNode(Node):
    def __init__(self, mode: str):
        super().__init__("stopping_node")
        self.mode = mode
        self.ticks = 0
        self.hot_path = HotPath(self)
        self.hot_path.timer(0.01, self._tick)

    def _tick(self) -> None:
        self.ticks += 1
        if self.ticks == 1:
            print("ticking", flush=True)
        if self.ticks == 3 and self.mode == "raise":
            raise RuntimeError("tick 3 failed")
        if self.ticks == 3 and self.mode == "stop_node":
            raise StopNode(3, "tick 3 ends it")

    def safe_stop(self, reason: str) -> None:
        print(f"safe_stop: {reason}", flush=True)


if __name__ == "__main__":
    mode = sys.argv[1]
    sys.exit(run_node(lambda: StoppingNode(mode), sys.argv[2:]))
