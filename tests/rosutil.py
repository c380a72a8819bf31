"""In-process ROS 2 test helpers: a private Context and deadline-bounded spins."""
from __future__ import annotations

import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from exo_bringup.domain import lease_domain
from exo_bringup.environment import environment, ros_environment
from exo_common.cdr import JointStateEncoder, decode_joint_state
from exo_common.ros import REPORT_QOS, STATE_QOS


class Graph:
    """Nodes in one private context, spun together, on a domain leased as exo run
    leases one (no run or other test shares it) with the same host-only settings."""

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


DT_NS = 1_000_000  # the default dt, 1 ms


def state_message(index, q, effort=(0.0, 0.0)):
    """A sensor_msgs/JointState for sample ``index`` (hip, knee), at rest."""
    msg = JointState(name=["hip", "knee"], position=list(q), velocity=[0.0, 0.0],
                     effort=list(effort))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(index * DT_NS, 1_000_000_000)
    return msg


def raw_state(index, names=("hip", "knee"), position=(0.5, -0.1), velocity=(0.0, 0.0),
              effort=(0.0, 0.0)) -> bytes:
    """The serialized JointState of sample ``index``; any names and sizes, to be refused."""
    sec, nanosec = divmod(index * DT_NS, 1_000_000_000)
    return JointStateEncoder(names).encode(sec, nanosec, position, velocity, effort)


def stamp_ns(data: bytes) -> int:
    sec, nanosec, *_ = decode_joint_state(data)
    return sec * 1_000_000_000 + nanosec


def call_trigger(graph, node, service):
    """Call a std_srvs/Trigger service from ``node``; the reply."""
    client = node.create_client(Trigger, service)
    assert graph.spin_until(client.service_is_ready)
    future = client.call_async(Trigger.Request())
    assert graph.spin_until(future.done)
    return future.result()


def collect(node, msg_type, topic, qos, raw=False) -> list:
    """The list every message ``node`` receives on ``topic`` is appended to."""
    got = []
    node.create_subscription(msg_type, topic, got.append, qos, raw=raw)
    return got


def diagnostics(node, name) -> list:
    """The list every /diagnostics status called ``name`` is appended to."""
    got = []
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda msg: got.extend(s for s in msg.status if s.name == name),
                             REPORT_QOS)
    return got


class Bystander:
    """A process's own node on another run's domain (as any rclpy program on the host would
    join it), spun in a thread: every /joint_states and /joint_command sample it receives, as
    (stamp ns, effort), and every /diagnostics status."""

    def __init__(self, domain_id: int):
        import threading

        with environment(ros_environment(domain_id)):
            self.context = Context()
            rclpy.init(context=self.context, domain_id=domain_id)
            self.node = rclpy.create_node("bystander", context=self.context)
        self.states, self.commands, self.statuses = [], [], []
        for topic, got in (("/joint_states", self.states), ("/joint_command", self.commands)):
            self.node.create_subscription(
                JointState, topic, lambda data, got=got: got.append(_stamp_and_effort(data)),
                STATE_QOS, raw=True)
        self.node.create_subscription(DiagnosticArray, "/diagnostics",
                                      lambda msg: self.statuses.extend(msg.status), REPORT_QOS)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def collect(self, msg_type, topic: str, qos) -> list:
        """The list every message of ``topic`` this node receives is appended to (call it
        before the run: the node is spun meanwhile)."""
        return collect(self.node, msg_type, topic, qos)

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.01)
        except ExternalShutdownException:
            pass

    def close(self) -> None:
        self.context.try_shutdown()
        self._thread.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()


def _stamp_and_effort(data: bytes) -> tuple[int, tuple[float, ...]]:
    sec, nanosec, _names, _position, _velocity, effort = decode_joint_state(data)
    return sec * 1_000_000_000 + nanosec, effort
