"""In-process ROS 2 test helpers: a private Context and deadline-bounded spins."""
from __future__ import annotations

import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from exo_bringup.domain import lease_domain
from exo_bringup.orchestrator import environment, ros_environment


class Graph:
    """Nodes in one private context, spun together, on a domain leased as exo run
    leases one (no run or other test shares it) with the same localhost-only settings."""

    def __init__(self):
        self.lease = lease_domain({})
        self._environment = environment(ros_environment(self.lease.domain_id))
        self._environment.__enter__()
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.lease.domain_id)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes = []
        self._served = []  # nodes whose hot path spin_until serves

    def add(self, node, serve_hot_path: bool = True):
        """Spin ``node``; its hot path too unless a thread of the test serves it."""
        self.nodes.append(node)
        if serve_hot_path:
            self._served.append(node)
        self.executor.add_node(node)
        return node

    def node(self, name: str):
        return self.add(rclpy.create_node(name, context=self.context))

    def spin_until(self, condition, timeout: float = 10.0) -> bool:
        """Spin executor and hot paths until condition() or the deadline; True if met."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.005)
            for node in self._served:
                hot_path = getattr(node, "hot_path", None)
                if hot_path is not None:
                    hot_path.take_all()
        return condition()

    def close(self):
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        self.context.try_shutdown()
        self._environment.__exit__(None, None, None)
        self.lease.release()
