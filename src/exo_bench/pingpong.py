"""The graph floors of ``exo bench``: raw publish/subscribe ping-pong between two processes.

A ping-pong of a /joint_states-sized message over the graph's transport, QoS and
Fast DDS settings, whatever the nodes do with the messages: each round trip is
:data:`HOPS_PER_ROUND_TRIP` hops (:mod:`exo_bench.suite` turns that into the
lockstep ceiling). How both ends serve their subscription (``loop``):

* ``executor``: rclpy's SingleThreadedExecutor, the way most rclpy code is written;
* ``hot_path``: :class:`exo_common.ros.HotPath`, the wait loop the plant and the
  controller use;
* ``events_executor``: ``rclpy.experimental.EventsExecutor``, spun in the main
  thread of each process. It is known to hang, so the bench runs it only when asked
  and in a subprocess with a hard timeout (``--measure``).

With a ``period`` the pings are not sent back to back but one per period from a
HotPath timer, as the realtime plant sends its samples: ping 0 goes out as the timer is
made and ping k is due k periods later, on the plant's schedule (TickSchedule.for_timer);
a wake-up sends every ping that is due (a late wake-up catches up, as the plant's does).
The round-trip times are then the floor of the realtime state-to-command latency,
wake-ups included, and a pong that comes back
after the next ping went out (``late_by_schedule``) is the floor of the plant's
stale-command ticks (a command that came after the next sample's tick). ``late`` counts
the round trips over a period.
Each measurement also times the echo process from its start until both topics
are matched (``connect_s``), the floor of the graph's start-up.

``python -m exo_bench.pingpong [--loop LOOP]`` is the echo process;
``python -m exo_bench.pingpong --measure SECONDS [--loop LOOP]`` measures and
prints the figures as JSON.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time

from exo_common.errors import ExoError
from exo_plant.timing import TickSchedule, percentiles

PING, PONG = "/exo_bench/ping", "/exo_bench/pong"
HOPS_PER_ROUND_TRIP = 2  # the ping out, the pong back
LOOPS = ("executor", "hot_path", "events_executor")
CONNECT_TIMEOUT = 30.0


class PingPongError(ExoError, RuntimeError):
    """The echo process did not start or never connected; one line."""


def _echo_node(loop: str):
    """A node that publishes every /exo_bench/ping message's bytes back on /exo_bench/pong."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from exo_common.ros import COMMAND_QOS, STATE_QOS, HotPath, hot_publisher

    node = Node("exo_bench_echo")
    pong = hot_publisher(node, JointState, PONG, COMMAND_QOS)
    if loop == "hot_path":
        node.hot_path = HotPath(node)
        node.hot_path.subscribe(JointState, PING, pong.publish, STATE_QOS)
    else:
        node.create_subscription(JointState, PING, pong.publish, STATE_QOS, raw=True)
    return node


def _echo_with_events_executor(ros_args: list[str]) -> int:
    """The echo node spun by EventsExecutor in the main thread, until SIGINT or SIGTERM
    (rclpy's own handlers shut the context down, which wakes the executor)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor

    rclpy.init(args=ros_args)
    try:
        executor = EventsExecutor()
        executor.add_node(_echo_node("events_executor"))
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
    return 0


def main(argv=None) -> int:
    from exo_common.ros import run_node

    parser = argparse.ArgumentParser(description="exo bench's ping-pong: the echo process, "
                                                 "or with --measure the measuring end")
    parser.add_argument("--loop", choices=LOOPS, default="executor")
    parser.add_argument("--measure", type=float, metavar="SECONDS",
                        help="measure for SECONDS (starting an echo process) and print the "
                             "figures as JSON")
    args, ros_args = parser.parse_known_args(argv)
    if args.measure is not None:
        try:
            print(json.dumps(measure(args.measure, args.loop)))
        except PingPongError as err:
            print(f"error: {err}", file=sys.stderr)
            return 1
        return 0
    if args.loop == "events_executor":
        return _echo_with_events_executor(ros_args)
    return run_node(lambda: _echo_node(args.loop), ros_args)


def measure(seconds: float, loop: str = "hot_path", warmup: float = 0.5,
            period: float | None = None, priority: int = 0) -> dict:
    """Round trips per second and round-trip times over ``seconds`` after a warm-up, and
    the echo process's time to connect; with ``period`` (hot path only), one ping per
    period and how many came back late. With ``priority``, both ends run under
    SCHED_FIFO, as ``exo run``'s plant and controller do."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState

    from exo_bringup.domain import lease_domain
    from exo_bringup.environment import environment, ros_environment
    from exo_common.cdr import JointStateEncoder, decode_joint_state
    from exo_common.realtime import RT_PRIORITY_ENV, fifo_thread
    from exo_common.ros import COMMAND_QOS, STATE_QOS, HotPath, hot_publisher

    if loop not in LOOPS:
        raise ValueError(f"loop: expected one of {LOOPS}, got {loop!r}")
    if period is not None and loop != "hot_path":
        raise ValueError("a paced ping-pong runs on the hot path: loop='hot_path'")
    payload = JointStateEncoder().encode(1, 2, (0.1, 0.2), (0.3, 0.4), (5.0, 6.0))
    echo_log = tempfile.TemporaryFile("w+")
    lease = lease_domain()
    ros_env = ros_environment(lease.domain_id)
    child = None
    context = Context()
    node = None
    executor = None
    try:
        with environment(ros_env), fifo_thread(priority):
            echo_env = dict(os.environ)
            echo_env.pop(RT_PRIORITY_ENV, None)
            if priority:
                echo_env[RT_PRIORITY_ENV] = str(priority)
            launched = time.perf_counter()
            child = subprocess.Popen([sys.executable, "-m", "exo_bench.pingpong",
                                      "--loop", loop], env=echo_env,
                                     stdout=subprocess.DEVNULL, stderr=echo_log)
            rclpy.init(context=context, domain_id=lease.domain_id,
                       signal_handler_options=SignalHandlerOptions.NO)
            node = rclpy.create_node("exo_bench_ping", context=context)
            if loop == "events_executor":
                from rclpy.experimental import EventsExecutor

                executor = EventsExecutor(context=context)
            else:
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
            pong_at: dict[int, float] = {}
            schedule: list[TickSchedule] = []

            def on_paced_pong(data):
                now = time.perf_counter()
                sequence = decode_joint_state(data)[0]
                pong_at[sequence] = now
                if window["start"] <= paced_sent[sequence] < window["end"]:
                    times.append(now - paced_sent[sequence])

            def on_period():
                now = time.perf_counter()
                if now >= window["end"] + 0.1:
                    context.try_shutdown()
                    return
                if not schedule:  # as the plant's: from the timer's creation (ping 0)
                    schedule.append(TickSchedule.for_timer(paced_sent[0], now, period))
                for sequence in range(len(paced_sent), schedule[0].due(now) + 1):
                    paced_sent[sequence] = now
                    ping.publish(encoder.encode(sequence, 0, (0.1, 0.2), (0.3, 0.4),
                                                (5.0, 6.0)))

            hot_path = HotPath(node) if loop == "hot_path" else None
            if period is not None:
                hot_path.subscribe(JointState, PONG, on_paced_pong, COMMAND_QOS)
            elif hot_path is not None:
                hot_path.subscribe(JointState, PONG, on_pong, COMMAND_QOS)
            else:
                node.create_subscription(JointState, PONG, on_pong, COMMAND_QOS, raw=True)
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
            connect_s = time.perf_counter() - launched
            time.sleep(0.5)  # both ends have matched both topics (discovery is not symmetric)
            begin = time.perf_counter()
            window["start"], window["end"] = begin + warmup, begin + warmup + seconds
            if period is not None:
                # ping 0 now, as the plant publishes sample 0 when it creates its timer
                paced_sent[0] = time.perf_counter()
                ping.publish(encoder.encode(0, 0, (0.1, 0.2), (0.3, 0.4), (5.0, 6.0)))
                hot_path.timer(period, on_period)
            else:
                sent[0] = time.perf_counter()
                ping.publish(payload)
            if hot_path is not None:
                stopper = threading.Timer(warmup + seconds + 5.0, context.try_shutdown)
                stopper.start()
                hot_path.spin()
                stopper.cancel()
            else:
                try:
                    while context.ok():
                        executor.spin_once(timeout_sec=0.1)
                        if time.perf_counter() > window["end"] + 5.0:
                            break
                except ExternalShutdownException:
                    pass  # EventsExecutor's way of ending on the shutdown on_pong asked for
    finally:
        if executor is not None:
            executor.shutdown()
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
    figures = {"loop": loop, "realtime_priority": priority, "connect_s": connect_s,
               "round_trips": len(times), "rtt_us": percentiles([t * 1e6 for t in times]),
               "hops_per_round_trip": HOPS_PER_ROUND_TRIP}
    if period is None:  # back to back: the rate is what the transport allows
        figures["round_trips_per_s"] = len(times) / sum(times)
    else:
        in_window = [k for k, t in paced_sent.items() if window["start"] <= t < window["end"]]
        figures.update(period_s=period, pings=len(in_window),
                       lost=len(in_window) - len(times),
                       late=sum(1 for t in times if t > period),
                       late_by_schedule=sum(
                           1 for k in in_window if k + 1 in paced_sent
                           and pong_at.get(k, math.inf) > paced_sent[k + 1]))
    return figures


if __name__ == "__main__":
    raise SystemExit(main())
