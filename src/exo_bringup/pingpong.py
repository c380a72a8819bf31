"""The graph floor of ``exo bench``: raw publish/subscribe ping-pong between two processes.

One lockstep sample is one round trip between two processes (the plant's
/joint_states to the controller, its /joint_command back): two hops. A raw
ping-pong of a /joint_states-sized message over the same transport, QoS and
Fast DDS settings therefore bounds the lockstep rate at ``round trips/s`` samples
per second, whatever the nodes do with the messages.

Two variants: ``executor`` (rclpy's SingleThreadedExecutor in both processes,
the way most rclpy code is written) and ``hot_path`` (both served by
:class:`exo_common.ros.HotPath`, the wait loop the plant and the controller use).
With a ``period`` the pings are not sent back to back but one per period from a
HotPath timer, as the realtime plant sends its samples: the round-trip times
are then the floor of the realtime state-to-command latency, wake-ups included.

``python -m exo_bringup.pingpong [--hot-path]`` is the echo process.
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import threading
import time

PING, PONG = "/exo_bench/ping", "/exo_bench/pong"
HOPS_PER_ROUND_TRIP = 2
CONNECT_TIMEOUT = 30.0


class PingPongError(RuntimeError):
    """The echo process did not start or never connected; one line."""


def _percentiles_us(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"p50": None, "p99": None, "max": None}
    ordered = sorted(values)

    def at(q):
        return ordered[min(len(ordered) - 1, int(math.ceil(q * len(ordered))) - 1)] * 1e6

    return {"p50": at(0.50), "p99": at(0.99), "max": ordered[-1] * 1e6}


def _echo_node(hot_path: bool):
    """A node that publishes every /exo_bench/ping message's bytes back on /exo_bench/pong."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from exo_common.ros import COMMAND_QOS, STATE_QOS, HotPath, hot_publisher

    node = Node("exo_bench_echo")
    pong = hot_publisher(node, JointState, PONG, COMMAND_QOS)
    if hot_path:
        node.hot_path = HotPath(node)
        node.hot_path.subscribe(JointState, PING, pong.publish, STATE_QOS)
    else:
        node.create_subscription(JointState, PING, pong.publish, STATE_QOS, raw=True)
    return node


def echo_main(argv=None) -> int:
    from exo_common.ros import run_node

    parser = argparse.ArgumentParser(description="exo bench's ping-pong echo process")
    parser.add_argument("--hot-path", action="store_true")
    args, ros_args = parser.parse_known_args(argv)
    return run_node(lambda: _echo_node(args.hot_path), ros_args)


def measure(seconds: float, hot_path: bool, warmup: float = 0.5,
            period: float | None = None, priority: int = 0) -> dict:
    """Round trips per second and round-trip times over ``seconds`` after a warm-up;
    with ``period`` (hot path only), one ping per period and how many came back late.
    With ``priority``, both ends run under SCHED_FIFO, as ``exo run``'s plant and
    controller do."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState

    from exo_common.cdr import JointStateEncoder, decode_joint_state
    from exo_common.realtime import RT_PRIORITY_ENV, fifo_thread
    from exo_common.ros import COMMAND_QOS, STATE_QOS, HotPath, hot_publisher

    from .domain import lease_domain
    from .orchestrator import environment, ros_environment

    if period is not None and not hot_path:
        raise ValueError("a paced ping-pong runs on the hot path: hot_path=True")
    payload = JointStateEncoder().encode(1, 2, (0.1, 0.2), (0.3, 0.4), (5.0, 6.0))
    echo_log = tempfile.TemporaryFile("w+")
    lease = lease_domain()
    ros_env = ros_environment(lease.domain_id)
    child = None
    context = Context()
    node = None
    try:
        with environment(ros_env), fifo_thread(priority):
            command = [sys.executable, "-m", "exo_bringup.pingpong"]
            echo_env = dict(os.environ)
            echo_env.pop(RT_PRIORITY_ENV, None)
            if priority:
                echo_env[RT_PRIORITY_ENV] = str(priority)
            child = subprocess.Popen(command + (["--hot-path"] if hot_path else []),
                                     env=echo_env, stdout=subprocess.DEVNULL,
                                     stderr=echo_log)
            rclpy.init(context=context, domain_id=lease.domain_id,
                       signal_handler_options=SignalHandlerOptions.NO)
            node = rclpy.create_node("exo_bench_ping", context=context)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            ping = hot_publisher(node, JointState, PING, STATE_QOS)
            times: list[float] = []
            sent = [0.0]
            window = {"start": math.inf, "end": math.inf}

            def on_pong(_data):
                now = time.perf_counter()
                if window["start"] <= now < window["end"]:
                    times.append(now - sent[0])
                elif now >= window["end"]:
                    context.try_shutdown()
                    return
                sent[0] = time.perf_counter()
                ping.publish(payload)

            encoder = JointStateEncoder()
            paced_sent: dict[int, float] = {}

            def on_paced_pong(data):
                now = time.perf_counter()
                sequence = decode_joint_state(data)[0]
                if window["start"] <= paced_sent[sequence] < window["end"]:
                    times.append(now - paced_sent[sequence])

            def on_period():
                now = time.perf_counter()
                if now >= window["end"] + 0.1:
                    context.try_shutdown()
                    return
                sequence = len(paced_sent)
                paced_sent[sequence] = now
                ping.publish(encoder.encode(sequence, 0, (0.1, 0.2), (0.3, 0.4), (5.0, 6.0)))

            if period is not None:
                loop = HotPath(node)
                loop.subscribe(JointState, PONG, on_paced_pong, COMMAND_QOS)
            elif hot_path:
                loop = HotPath(node)
                loop.subscribe(JointState, PONG, on_pong, COMMAND_QOS)
            else:
                pong = node.create_subscription(JointState, PONG, on_pong, COMMAND_QOS,
                                                raw=True)
            deadline = time.monotonic() + CONNECT_TIMEOUT
            while ping.get_subscription_count() < 1 or node.count_publishers(PONG) < 1:
                executor.spin_once(timeout_sec=0.05)
                if child.poll() is not None:
                    echo_log.seek(0)
                    last = (echo_log.read().strip().splitlines() or ["no output"])[-1]
                    raise PingPongError(f"the echo process exited with status "
                                        f"{child.returncode}: {last}")
                if time.monotonic() > deadline:
                    raise PingPongError(f"the echo process never connected within "
                                        f"{CONNECT_TIMEOUT:g} s")
            time.sleep(0.5)  # both ends have matched both topics (discovery is not symmetric)
            begin = time.perf_counter()
            window["start"], window["end"] = begin + warmup, begin + warmup + seconds
            if period is not None:
                loop.timer(period, on_period)
            else:
                sent[0] = time.perf_counter()
                ping.publish(payload)
            if hot_path:
                stopper = threading.Timer(warmup + seconds + 5.0, context.try_shutdown)
                stopper.start()
                loop.spin()
                stopper.cancel()
            else:
                while context.ok():
                    executor.spin_once(timeout_sec=0.1)
                    if time.perf_counter() > window["end"] + 5.0:
                        break
                del pong
    finally:
        if node is not None:
            node.destroy_node()
        context.try_shutdown()
        if child is not None:
            child.terminate()
            try:
                child.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
        echo_log.close()
        lease.release()
    if not times:
        raise PingPongError("no round trip completed")
    figures = {"variant": "hot_path" if hot_path else "executor", "realtime_priority": priority,
               "round_trips": len(times),
               "rtt_us": _percentiles_us(times), "hops_per_round_trip": HOPS_PER_ROUND_TRIP}
    if period is None:  # back to back: the rate is what the transport allows
        figures["round_trips_per_s"] = len(times) / sum(times)
    else:
        sent_in_window = sum(1 for t in paced_sent.values()
                             if window["start"] <= t < window["end"])
        figures.update(variant="paced", period_s=period, pings=sent_in_window,
                       lost=sent_in_window - len(times),
                       late=sum(1 for t in times if t > period))
    return figures


if __name__ == "__main__":
    raise SystemExit(echo_main())
