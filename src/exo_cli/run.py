"""``exo run``: a scenario through the ROS 2 graph (exo_bringup.orchestrator), optionally
recorded into a bag and served live to Foxglove (--foxglove and its options)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from exo_bringup.ws_guard import new_token, normalize_origin, view_url
from exo_common.errors import UsageError
from exo_common.realtime import parse_rt_priority
from exo_controller.adrc import CONTROLLER_TYPES
from exo_sim.results import metrics_table, write_metrics_json

from .common import (
    PARAMS_FILE_HELP,
    add_params_file,
    load,
    output_folder,
    print_events,
    switch,
)

DEFAULT_FOXGLOVE_PORT = 8765  # Foxglove's own default


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"expected a port in 1..65535, got {text!r}")
    return port


def _origin(text: str) -> str:
    try:
        return normalize_origin(text)
    except UsageError as err:
        raise argparse.ArgumentTypeError(str(err).removeprefix("--foxglove-origin ")) from None


def register(commands) -> None:
    """Add ``exo run`` to the subcommands ``commands``."""
    command = commands.add_parser(
        "run", help="run a scenario through the ROS 2 graph (four node processes)",
        description="Start exo_plant, exo_trajectory, exo_controller and exo_metrics as "
                    "processes, run the scenario, print the indices and write "
                    "OUT/metrics.json.")
    command.add_argument("--scenario", required=True, help="scenario name (exo scenarios)")
    command.add_argument("--controller", choices=CONTROLLER_TYPES,
                         help="control law at start (default: the scenario's)")
    command.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                         help="lockstep (deterministic, default) or realtime (1 kHz wall clock)")
    command.add_argument("--duration", type=float, metavar="T",
                         help="seconds to run (default: the scenario's)")
    command.add_argument("--switch", type=switch, action="append", default=[], metavar="T=C",
                         help="set controller_type to C when the plant's clock reaches T "
                              "(repeatable)")
    add_params_file(command, PARAMS_FILE_HELP + "; each node process gets it after the "
                    "scenario's files")
    command.add_argument("--bag", type=Path, metavar="DIR",
                         help="record the run into a rosbag2 bag (MCAP) at DIR")
    command.add_argument("--rt-priority", type=parse_rt_priority, metavar="N",
                         help="run exo_plant and exo_controller under SCHED_FIFO priority N "
                              "(1-99; needs root, CAP_SYS_NICE or RLIMIT_RTPRIO), 0 for normal "
                              "scheduling "
                              "(default: 50 in realtime mode where permitted, else 0)")
    command.add_argument("--fastdds-profile", type=Path, metavar="FILE",
                         help="a Fast DDS XML profile for every process of the run, in place of "
                              "the shipped host-only one; the run is refused (exit 2) when it "
                              "makes a process listen beyond this host (docs/safety.md)")
    command.add_argument("--foxglove", type=_port, nargs="?", const=DEFAULT_FOXGLOVE_PORT,
                         metavar="PORT",
                         help="serve the run live to Foxglove (a Foxglove SDK WebSocket server "
                              f"on PORT, default {DEFAULT_FOXGLOVE_PORT}; docs/foxglove.md)")
    command.add_argument("--foxglove-host", metavar="HOST",
                         help="the address the Foxglove server binds (default 127.0.0.1; "
                              "native clients need no token: beyond loopback anyone who "
                              "reaches it watches)")
    command.add_argument("--foxglove-allow-set", action="store_true",
                         help="let Foxglove clients set exo_controller's parameters (default: "
                              "read-only, a set is refused)")
    command.add_argument("--foxglove-origin", type=_origin, action="append", default=[],
                         metavar="URL",
                         help="a web origin whose pages may connect without the run's token, "
                              "e.g. https://app.foxglove.dev (repeatable; default: a page "
                              "connects only with the token URL printed at the start)")
    command.add_argument("--out", type=Path, metavar="DIR",
                         help="output directory (default: results/run/SCENARIO_CONTROLLER_MODE)")
    command.set_defaults(handler=run)


def run(args) -> int:
    """``exo run``: start the graph, run (with progress), print the run's account, write."""
    from exo_bringup.orchestrator import RunRequest, run_graph

    scenario = load(args)
    law = args.controller or scenario.controller.controller_type
    if args.bag is not None and args.bag.exists():
        raise UsageError(f"--bag {args.bag}: already exists; choose a new directory")
    out = output_folder(args.out or Path("results") / "run" / f"{scenario.name}_{law}_{args.mode}")
    if args.fastdds_profile is not None and not args.fastdds_profile.is_file():
        raise UsageError(f"--fastdds-profile {args.fastdds_profile}: no such file")
    if args.foxglove is None:
        for flag, given in (("--foxglove-host", args.foxglove_host is not None),
                            ("--foxglove-allow-set", args.foxglove_allow_set),
                            ("--foxglove-origin", args.foxglove_origin)):
            if given:
                raise UsageError(f"{flag}: only with --foxglove")
    host = args.foxglove_host or "127.0.0.1"
    token = new_token() if args.foxglove is not None else None
    request = RunRequest(scenario, law, args.mode, None, tuple(args.switch), args.bag, out,
                         args.rt_priority, fastdds_profile=args.fastdds_profile,
                         foxglove_port=args.foxglove, foxglove_host=host,
                         foxglove_token=token, foxglove_origins=tuple(args.foxglove_origin),
                         foxglove_allow_set=args.foxglove_allow_set)
    if args.foxglove is not None:
        from exo_bringup.network import is_loopback

        if not is_loopback(host):
            print(f"warning: --foxglove-host {host}: the Foxglove server has no "
                  f"authentication for native clients: anyone who reaches "
                  f"{host}:{args.foxglove} watches the run"
                  + (" and can set exo_controller's parameters" if args.foxglove_allow_set
                     else ""), file=sys.stderr)
        print(f"foxglove: {view_url(host, args.foxglove, token)} (Foxglove: Open "
              "connection, Foxglove WebSocket, this URL; layout: "
              "config/foxglove/exo_adrc.json; parameters "
              + ("settable" if args.foxglove_allow_set
                 else "read-only, --foxglove-allow-set to set them") + ")", file=sys.stderr)
    tty = sys.stderr.isatty()
    reported = [0.0]

    def progress(t: float, duration: float, rate: float) -> None:
        if tty:
            print(f"\r  t = {t:6.2f} / {duration:.2f} s  ({rate:.2f}x real time)", end="",
                  file=sys.stderr, flush=True)
        elif t - reported[0] >= duration / 4:
            reported[0] = t
            print(f"  t = {t:.2f} / {duration:.2f} s ({rate:.2f}x real time)", file=sys.stderr)

    try:
        document = run_graph(request, progress)
    finally:
        if tty:
            print(file=sys.stderr)  # ends the progress line
    path = write_metrics_json(out, document)
    timing = document["timing"]
    print(f"{scenario.name}  {law}  {args.mode}  {document['duration']:.3f} s  "
          f"{document['samples']} samples  (start-up {timing['startup_s']:.2f} s, "
          f"{timing['real_time_factor']:.2f}x real time, ROS_DOMAIN_ID "
          f"{document['ros_domain_id']})")
    print(document["network"]["summary"])
    print_events(document)
    if args.mode == "realtime":
        latency, gap = timing["latency_ms"], timing["tick_gap_ms"]
        print(f"realtime: {timing['achieved_rate_hz']:.1f} Hz, tick gap p99 {gap['p99']:.3f} ms,"
              f" latency p50/p99/max {latency['p50']:.3f}/{latency['p99']:.3f}/"
              f"{latency['max']:.3f} ms, {timing['commands_missed_tick']} commands missed "
              f"their tick, {timing['stale_command_ticks']} stale-command ticks")
    priority = timing["realtime_priority"]
    print(f"scheduling: SCHED_FIFO {priority} for exo_plant and exo_controller" if priority
          else "scheduling: normal (SCHED_FIFO not asked for or not permitted: "
               "--rt-priority needs root, CAP_SYS_NICE or RLIMIT_RTPRIO)")
    if document["lost_samples"] or document["rejected_samples"]:
        print(f"warning: exo_metrics lost {document['lost_samples']} and refused "
              f"{document['rejected_samples']} samples")
    print(metrics_table(document["joints"]))
    if document["foxglove"]:
        live = document["foxglove"]
        refused = ", ".join(f"{n} for {why}" for why, n in
                            live["clients_disconnected"].items())
        print(f"foxglove: {live['clients']} client(s)"
              + (f", disconnected: {refused}" if refused else "")
              + f"; parameters set {live['parameters_accepted']}, refused "
                f"{live['parameters_refused']}"
              + (f", {live['parameter_sets_read_only']} set(s) refused as read-only "
                 "(--foxglove-allow-set)" if live["parameter_sets_read_only"] else ""))
    if document["bag"]:
        print(f"bag: {document['bag']}")
        if not document["bag_complete"]:
            print(f"warning: the bag is missing samples of the run's "
                  f"{document['samples']}: it holds {document['bag_samples']}")
    print(f"wrote {path}")
    return 0
