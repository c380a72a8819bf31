"""The live view's cost and its first frame (issue 15, item 3), in pairs of runs.

``python -m exo_bench.live_view [--pairs N] [--duration T] [--out FILE]`` runs N pairs of
realtime ``exo run`` processes on ``stride_nominal`` with SM-ADRC, each pair without and
with ``--foxglove`` in turn (which one goes first alternates from pair to pair, so that
a drift of the machine's load falls on both), the second with one client in a process of
its own (as Foxglove would be) subscribed to every channel and to the parameters'
updates, and reading all it is sent.
For each pair it compares the realtime figures of metrics.json (latency p50/p99/max,
tick gap p99, tick lateness p99, commands that missed their tick, stale-command ticks,
achieved rate) as with/without ratios, and the CPU time of the whole run (every process
of it, from wait4); the goal: the median ratio of each realtime figure at most 1.2 (the
CPU time's ratio is reported beside them: the issue's goal is on the realtime figures).
The run with --foxglove also publishes the observer's state (/exo/eso), as every
``exo run --foxglove`` does: the pair compares what a user runs. The client gives the first
frame: the wall time from the graph's connection (metrics.json
foxglove.graph_connected_unix) to its first /joint_states message; the goal: at most
1 s. It prints a table and writes the figures as JSON.

``--client PORT FILE`` is the client itself (what the bench starts).
"""
from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from exo_bringup.live_view import SERVED_TOPICS

SCENARIO, CONTROLLER = "stride_nominal", "sm_adrc"
RATIO_GOAL = 1.2
FIRST_FRAME_GOAL_S = 1.0
# (label, path in metrics.json "timing"): lower is better for each
FIGURES = (("latency p50 ms", ("latency_ms", "p50")), ("latency p99 ms", ("latency_ms", "p99")),
           ("latency max ms", ("latency_ms", "max")), ("tick gap p99 ms", ("tick_gap_ms", "p99")),
           ("tick lateness p99 ms", ("tick_lateness_ms", "p99")),
           ("commands missed tick", ("commands_missed_tick",)),
           ("stale-command ticks", ("stale_command_ticks",)))


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def client(port: int, out: Path) -> None:
    """Subscribe to every channel of the server on ``port`` and read until it closes;
    write when the first /joint_states message came (Unix time) and the counts."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    deadline = time.monotonic() + 120
    while True:  # until the run's server is up
        try:
            connection = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                                 max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.02)
    with connection as ws:
        channels = {}
        while set(channels.values()) != set(SERVED_TOPICS):
            message = ws.recv()
            if isinstance(message, str) and json.loads(message)["op"] == "advertise":
                channels.update({c["id"]: c["topic"] for c in json.loads(message)["channels"]})
        ws.send(json.dumps({"op": "subscribe",
                            "subscriptions": [{"id": i, "channelId": i} for i in channels]}))
        # and to the parameters, as Foxglove's Parameters panel does
        ws.send(json.dumps({"op": "getParameters", "parameterNames": [], "id": "all"}))
        counts = dict.fromkeys(SERVED_TOPICS, 0)
        first = None
        try:
            while True:
                message = ws.recv()
                if isinstance(message, str):
                    reply = json.loads(message)
                    if reply["op"] == "parameterValues" and reply.get("id") == "all":
                        ws.send(json.dumps({"op": "subscribeParameterUpdates",
                                            "parameterNames": [
                                                p["name"] for p in reply["parameters"]]}))
                elif message[0] == 1:
                    topic = channels[struct.unpack_from("<I", message, 1)[0]]
                    counts[topic] += 1
                    if first is None and topic == "/joint_states":
                        first = time.time()
        except ConnectionClosed:
            pass
    out.write_text(json.dumps({"first_joint_state_unix": first, "messages": counts}))


def _value(document: dict, path: tuple[str, ...]):
    value = document["timing"]
    for key in path:
        value = value[key]
    return value


def _run(duration: float, folder: Path, live: bool) -> dict:
    """One realtime run (with the live view and a client when ``live``): its metrics.json,
    the CPU seconds of all its processes, and the client's figures."""
    command = [sys.executable, "-m", "exo_cli", "run", "--scenario", SCENARIO,
               "--controller", CONTROLLER, "--mode", "realtime", "--duration", str(duration),
               "--out", str(folder)]
    watcher = None
    if live:
        port = _free_port()
        command += ["--foxglove", str(port)]
        watcher = subprocess.Popen([sys.executable, "-m", "exo_bench.live_view", "--client",
                                    str(port), str(folder / "client.json")])
    try:
        process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                   text=True)
        stderr = process.stderr.read()
        _, status, usage = os.wait4(process.pid, 0)  # its CPU time, its nodes' included
        process.returncode = os.waitstatus_to_exitcode(status)
        if process.returncode != 0:
            raise RuntimeError(f"exo run failed ({process.returncode}): {stderr.strip()}")
        if watcher is not None:
            watcher.wait(timeout=60)
    finally:
        if watcher is not None and watcher.poll() is None:
            watcher.kill()
            watcher.wait()
    result = {"metrics": json.loads((folder / "metrics.json").read_text()),
              "cpu_s": usage.ru_utime + usage.ru_stime}
    if watcher is not None:
        seen = json.loads((folder / "client.json").read_text())
        connected = result["metrics"]["foxglove"]["graph_connected_unix"]
        result["first_frame_s"] = (seen["first_joint_state_unix"] - connected
                                   if seen["first_joint_state_unix"] is not None else None)
        result["client_messages"] = seen["messages"]
    return result


def bench(pairs: int, duration: float, say=print) -> dict:
    """``pairs`` pairs of runs; the figures and the ratios per pair, and their medians."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="exo_live_view_bench_") as scratch:
        for pair in range(pairs):
            order = (False, True) if pair % 2 == 0 else (True, False)
            runs = {}
            for live in order:
                folder = Path(scratch) / f"pair{pair}_{'with' if live else 'without'}"
                runs[live] = _run(duration, folder, live)
            without, with_ = runs[False], runs[True]
            row = {"first_frame_s": with_["first_frame_s"],
                   "client_messages": with_["client_messages"],
                   "cpu_s": {"without": without["cpu_s"], "with": with_["cpu_s"]},
                   "figures": {}}
            for label, path in FIGURES:
                a, b = _value(without["metrics"], path), _value(with_["metrics"], path)
                # counts of zero on both sides compare as equal
                ratio = (b / a if a else (1.0 if not b else float("inf"))) \
                    if a is not None and b is not None else None
                row["figures"][label] = {"without": a, "with": b, "ratio": ratio}
            row["figures"]["achieved rate hz"] = {
                "without": without["metrics"]["timing"]["achieved_rate_hz"],
                "with": with_["metrics"]["timing"]["achieved_rate_hz"]}
            rows.append(row)
            say(f"pair {pair + 1}/{pairs}: first frame {row['first_frame_s']} s, latency p99 "
                f"ratio {row['figures']['latency p99 ms']['ratio']}, CPU "
                f"{without['cpu_s']:.1f} -> {with_['cpu_s']:.1f} s")
    # a figure a run did not give (None) has no ratio; it is left out of its median
    medians = {label: statistics.median(ratios) if ratios else None
               for label, ratios in ((label, [r["figures"][label]["ratio"] for r in rows
                                              if r["figures"][label]["ratio"] is not None])
                                     for label, _ in FIGURES)}
    medians["cpu"] = statistics.median(r["cpu_s"]["with"] / r["cpu_s"]["without"]
                                       for r in rows)
    first = [r["first_frame_s"] for r in rows if r["first_frame_s"] is not None]
    return {"scenario": SCENARIO, "controller": CONTROLLER, "mode": "realtime",
            "duration": duration, "pairs": rows, "median_ratios": medians,
            "ratio_goal": RATIO_GOAL, "first_frame_s_max": max(first) if first else None,
            "first_frame_goal_s": FIRST_FRAME_GOAL_S,
            "met": {"ratios": all(v is not None and v <= RATIO_GOAL
                                  for k, v in medians.items() if k != "cpu"),
                    "first_frame": bool(first) and len(first) == len(rows)
                    and max(first) <= FIRST_FRAME_GOAL_S}}


def table(document: dict) -> str:
    lines = [f"live view: {len(document['pairs'])} pairs of {document['duration']:g} s "
             f"realtime runs ({document['scenario']}, {document['controller']}), with/without "
             f"--foxglove and one client subscribed to everything",
             f"{'figure':24} {'median with/without':>20}  goal <= {document['ratio_goal']}"]
    for label, ratio in document["median_ratios"].items():
        lines.append(f"{label:24} {ratio:20.3f}" if ratio is not None else f"{label:24} {'-':>20}")
    lines.append(f"first frame after the graph connects: max {document['first_frame_s_max']} s "
                 f"(goal <= {document['first_frame_goal_s']} s)")
    lines.append(f"goals met: {document['met']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m exo_bench.live_view",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--duration", type=float, default=10.0, metavar="T")
    parser.add_argument("--out", type=Path, metavar="FILE")
    parser.add_argument("--client", nargs=2, metavar=("PORT", "FILE"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.client:
        client(int(args.client[0]), Path(args.client[1]))
        return 0
    document = bench(args.pairs, args.duration)
    print(table(document))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(document, indent=1) + "\n")
        print(f"wrote {args.out}")
    return 0 if all(document["met"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
