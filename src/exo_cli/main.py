"""``exo``: the command line of exo-adrc.

A mistake of the user's (unknown scenario, malformed file, bad option: a
:class:`~exo_common.errors.UsageError`) prints one line ``exo: error: ...`` and exits
with status 2. A run that failed (any other ExoError: the graph, the ROS domain, a
damaged bag, a diverging loop) prints one line and exits with status 1. Anything else
is a bug: it keeps its traceback, status 1.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from pathlib import Path

from exo_bringup.ws_guard import new_token, normalize_origin, view_url
from exo_common.data import config_dir
from exo_common.errors import Diverged, ExoError, UsageError
from exo_common.realtime import parse_rt_priority
from exo_controller.adrc import CONTROLLER_TYPES
from exo_sim.offline import Switch, run_offline
from exo_sim.results import metrics_table, write_metrics_json
from exo_sim.scenario import describe, list_scenarios, load_scenario

from . import sweep as sweep_command
from . import tune as tune_command
from .engine_options import output_folder

USAGE_ERROR = 2
RUN_FAILED = 1


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors in one line like every other error of exo."""

    def error(self, message):
        self.exit(USAGE_ERROR, f"exo: error: {self.prog.removeprefix('exo ')}: {message} "
                               f"(see {self.prog} --help)\n")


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


def _switch(text: str) -> Switch:
    try:
        return Switch.parse(text)
    except UsageError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


PARAMS_FILE_HELP = ("a standard ROS 2 parameter file layered last, after the scenario's "
                    "files, as --ros-args --params-file does, and validated as they are "
                    "(repeatable: a later file wins)")


def _add_params_file(command: argparse.ArgumentParser, help: str = PARAMS_FILE_HELP) -> None:
    command.add_argument("--params-file", type=Path, action="append", default=[],
                         metavar="FILE", help=help)


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="exo", description="Observer-based (ADRC) control of a 2-DOF exoskeleton.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                     parser_class=_Parser)

    offline = commands.add_parser(
        "offline", help="run a scenario's closed loop without ROS (fast, same numbers)",
        description="Run a scenario's closed loop at its dt without ROS; print the "
                    "indices and write OUT/metrics.json.")
    offline.add_argument("--scenario", required=True, help="scenario name (exo scenarios)")
    offline.add_argument("--controller", choices=CONTROLLER_TYPES,
                         help="control law at start (default: the scenario's)")
    offline.add_argument("--duration", type=float, metavar="T",
                         help="seconds to simulate (default: the scenario's)")
    offline.add_argument("--switch", type=_switch, action="append", default=[],
                         metavar="T=C", help="switch to controller C at time T (repeatable)")
    _add_params_file(offline)
    offline.add_argument("--out", type=Path, metavar="DIR",
                         help="output directory (default: results/offline/SCENARIO_CONTROLLER)")

    run = commands.add_parser(
        "run", help="run a scenario through the ROS 2 graph (four node processes)",
        description="Start exo_plant, exo_trajectory, exo_controller and exo_metrics as "
                    "processes, run the scenario, print the indices and write "
                    "OUT/metrics.json.")
    run.add_argument("--scenario", required=True, help="scenario name (exo scenarios)")
    run.add_argument("--controller", choices=CONTROLLER_TYPES,
                     help="control law at start (default: the scenario's)")
    run.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                     help="lockstep (deterministic, default) or realtime (1 kHz wall clock)")
    run.add_argument("--duration", type=float, metavar="T",
                     help="seconds to run (default: the scenario's)")
    run.add_argument("--switch", type=_switch, action="append", default=[], metavar="T=C",
                     help="set controller_type to C when the plant's clock reaches T "
                          "(repeatable)")
    _add_params_file(run, PARAMS_FILE_HELP + "; each node process gets it after the "
                     "scenario's files")
    run.add_argument("--bag", type=Path, metavar="DIR",
                     help="record the run into a rosbag2 bag (MCAP) at DIR")
    run.add_argument("--rt-priority", type=parse_rt_priority, metavar="N",
                     help="run exo_plant and exo_controller under SCHED_FIFO priority N "
                          "(1-99; needs root, CAP_SYS_NICE or RLIMIT_RTPRIO), 0 for normal "
                          "scheduling "
                          "(default: 50 in realtime mode where permitted, else 0)")
    run.add_argument("--fastdds-profile", type=Path, metavar="FILE",
                     help="a Fast DDS XML profile for every process of the run, in place of "
                          "the shipped host-only one; the run is refused (exit 2) when it "
                          "makes a process listen beyond this host (docs/safety.md)")
    run.add_argument("--foxglove", type=_port, nargs="?", const=DEFAULT_FOXGLOVE_PORT,
                     metavar="PORT",
                     help="serve the run live to Foxglove (a Foxglove SDK WebSocket server "
                          f"on PORT, default {DEFAULT_FOXGLOVE_PORT}; docs/foxglove.md)")
    run.add_argument("--foxglove-host", metavar="HOST",
                     help="the address the Foxglove server binds (default 127.0.0.1; "
                          "native clients need no token: beyond loopback anyone who "
                          "reaches it watches)")
    run.add_argument("--foxglove-allow-set", action="store_true",
                     help="let Foxglove clients set exo_controller's parameters (default: "
                          "read-only, a set is refused)")
    run.add_argument("--foxglove-origin", type=_origin, action="append", default=[],
                     metavar="URL",
                     help="a web origin whose pages may connect without the run's token, "
                          "e.g. https://app.foxglove.dev (repeatable; default: a page "
                          "connects only with the token URL printed at the start)")
    run.add_argument("--out", type=Path, metavar="DIR",
                     help="output directory (default: results/run/SCENARIO_CONTROLLER_MODE)")

    bag = commands.add_parser(
        "bag-metrics", help="recompute the indices from a recorded bag alone",
        description="Read /joint_states and /exo/reference from a bag recorded by "
                    "exo run --bag and print the indices (and, with --out, write metrics.json).")
    bag.add_argument("bag", type=Path, metavar="BAG", help="bag directory")
    bag.add_argument("--out", type=Path, metavar="DIR", help="write DIR/metrics.json")

    paper = commands.add_parser(
        "paper", help="the paper's study through the graph: report.md, figures, bags",
        description="Run the paper scenarios with the paper-matching configuration "
                    "(paper_match_*) and with the stable defaults (paper_*), and the stride "
                    "scenarios, with both laws through the graph (lockstep, recorded), then "
                    "write report.md with Tables II-IV beside the paper's, the claims' "
                    "verdicts, each run's exo stability verdict and the figures, all from "
                    "the bags (the stability from the configuration each bag recorded).")
    paper.add_argument("--out", type=Path, metavar="DIR",
                       help="output directory (default: results/paper; with --study, "
                            "where reproduction.md is written)")
    paper.add_argument("--duration", type=float, metavar="T",
                       help="seconds per run (default: the scenarios', 8 s); not with "
                            "--from-bags")
    _add_params_file(paper, PARAMS_FILE_HELP + ", on every run of the study; not with "
                     "--from-bags, and with --study only with --out")
    paper.add_argument("--population", type=int, default=None, metavar="N",
                       help="patients of the report's population section (every law on "
                            "clinical_uncertain with the paper's gains, the stable defaults "
                            "and the tuned gains; default: exo_population.comparison."
                            "POPULATION, 200); 0 leaves the section out")
    paper.add_argument("--from-bags", action="store_true",
                       help="do not run: regenerate report.md and the figures from OUT/bags")
    paper.add_argument("--study", action="store_true",
                       help="instead, run the interpretation study with the offline engine "
                            "and write OUT/reproduction.md, or without --out the project's "
                            "docs/reproduction.md (only at the scenarios' duration: a "
                            "shorter study needs --out)")

    stability = commands.add_parser(
        "stability", help="frozen-time linear stability of a scenario's closed loop",
        description="Linearise the whole closed loop (plant, both discrete ESOs, the law's "
                    "linear part, the b0 conversion) about the scenario's reference at its dt, "
                    "every --every s; print every interval where the spectral radius exceeds "
                    "1 and its mode's frequency; write OUT/stability.json and "
                    "OUT/stability.png. Exit status 1 when any interval is unstable.")
    stability.add_argument("--scenario", required=True, help="scenario name (exo scenarios)")
    stability.add_argument("--controller", choices=CONTROLLER_TYPES,
                           help="control law (default: the scenario's)")
    stability.add_argument("--every", type=float, metavar="S",
                           help="seconds between analysed times (default: "
                                "exo_analysis.stability.DEFAULT_EVERY, 0.005)")
    _add_params_file(stability)
    stability.add_argument("--out", type=Path, metavar="DIR",
                           help="output directory (default: "
                                "results/stability/SCENARIO_CONTROLLER)")

    compare = commands.add_parser(
        "compare", help="every law offline on the paper's nominal run and the clinical "
                        "scenarios, side by side",
        description="Run every law (controller_type) offline on paper_nominal, "
                    "clinical_stride, clinical_realistic and clinical_uncertain; write "
                    "OUT/compare.md, OUT/compare.json and one torque figure per scenario, "
                    "each run beside its exo stability verdict.")
    _add_params_file(compare, PARAMS_FILE_HELP + ", on every run")
    compare.add_argument("--out", type=Path, metavar="DIR",
                         help="output directory (default: results/compare)")

    plot = commands.add_parser("plot", help="draw the figures of a recorded bag",
                               description="Tracking, error, torque and (when recorded) "
                                           "disturbance-estimate figures of one bag, a "
                                           "stick-figure strip of the leg (a pose every "
                                           "0.25 s, the reference ghosted) and an "
                                           "animated GIF of the run.")
    plot.add_argument("bag", type=Path, metavar="BAG", help="bag directory")
    plot.add_argument("--out", type=Path, metavar="DIR",
                      help="output directory (default: BAG_figures beside the bag, so the "
                           "bags of one folder keep their figures apart)")

    commands.add_parser("scenarios", help="list the scenarios, one line each")

    urdf = commands.add_parser(
        "urdf", help="print the URDF of a scenario's leg",
        description="Print the URDF of the leg the scenario simulates (links, joints, "
                    "inertias from the plant parameters; joint limits from the "
                    "range-of-motion table and the torque limit): a --params-file with a "
                    "patient's model gives that patient's leg. /robot_description carries "
                    "the same text during a run.")
    urdf.add_argument("--scenario", default="paper_nominal",
                      help="scenario name (exo scenarios; default: paper_nominal)")
    _add_params_file(urdf)

    bench = commands.add_parser(
        "bench", help="measure speed: offline, lockstep and realtime graph, start-up",
        description="Measure the offline engine, the lockstep and realtime graph and the "
                    "start-up, each beside its goal and its floor (a numpy loop; a raw "
                    "rclpy ping-pong between two processes); print a table.")
    bench.add_argument("--quick", action="store_true",
                       help="fewer repeats and shorter graph runs (within a minute)")
    bench.add_argument("--out", type=Path, metavar="FILE", help="write the figures as JSON")
    bench.add_argument("--try-events-executor", action="store_true",
                       help="also time rclpy.experimental.EventsExecutor in the ping-pong (in "
                            "a subprocess with a hard timeout: it has hung here)")

    sweep_command.register(commands, _add_params_file)
    tune_command.register(commands, _add_params_file)
    return parser


def _print_progress(t: float, duration: float) -> None:
    print(f"\r  t = {t:7.2f} / {duration:.2f} s", end="", file=sys.stderr, flush=True)


def _load(args):
    """The scenario, with --duration validated as the trajectory's duration parameter."""
    overrides = None
    if getattr(args, "duration", None) is not None:
        overrides = {"exo_trajectory": {"duration": args.duration}}
    return load_scenario(args.scenario, overrides, params_files=tuple(args.params_file))


def _print_events(document: dict) -> None:
    """What a run's metrics.json records beside its indices, offline and graph alike."""
    for violation in document["reference_limit_violations"]:
        print(f"warning: reference leaves a limit: {violation}")
    for entry in document["switches"]:
        if not entry["accepted"]:
            print(f"switch to {entry['to']} refused: {entry['reason']}")
        elif "torque_step" in entry:
            step = entry["torque_step"]
            print(f"switch at t = {entry['time']:.3f} s to {entry['to']}: torque step "
                  f"hip {step['hip']:+.3f} N m, knee {step['knee']:+.3f} N m")
    if document["safety_fault"]:
        fault = document["safety_fault"]
        print(f"SAFETY FAULT at t = {fault['time']:.3f} s: {fault['reason']}; zero torque "
              "from then on")
    saturated = document["saturated_ticks"]
    if saturated["hip"] or saturated["knee"]:
        print(f"torque limit reached on {saturated['hip']} hip and {saturated['knee']} knee "
              "samples")


def _offline(args) -> int:
    scenario = _load(args)
    law = args.controller or scenario.controller.controller_type
    out = output_folder(args.out or Path("results") / "offline" / f"{scenario.name}_{law}")
    try:
        result = run_offline(scenario, args.controller, None, tuple(args.switch),
                             progress=_print_progress if sys.stderr.isatty() else None)
    except Diverged as err:
        print(f"exo: error: the closed loop diverged: {err}", file=sys.stderr)
        return RUN_FAILED
    if sys.stderr.isatty():
        print(file=sys.stderr)
    document = result.as_json("offline")
    path = write_metrics_json(out, document)
    print(f"{scenario.name}  {result.controller}  offline  {result.duration:.3f} s  "
          f"{result.samples} samples  ({result.wall_time:.3f} s wall)")
    _print_events(document)
    print(metrics_table(result.joints))
    print(f"wrote {path}")
    return 0


def _run(args) -> int:
    from exo_bringup.orchestrator import RunRequest, run_graph

    scenario = _load(args)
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
    _print_events(document)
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


def _bag_metrics(args) -> int:
    from exo_analysis.bag import bag_metrics

    summary = bag_metrics(args.bag)
    print(f"{args.bag}: {summary['samples']} samples, dt {summary['dt']:g} s"
          + (f", {summary['lost_samples']} lost" if summary["lost_samples"] else ""))
    print(metrics_table(summary["joints"]))
    if args.out:
        print(f"wrote {write_metrics_json(args.out, dict(summary, bag=str(args.bag)))}")
    return 0


def _paper(args) -> int:
    from exo_analysis import paper
    from exo_analysis import report as report_md

    if args.population not in (None, 0):  # refused before the graph runs, not after
        from exo_sim.patients import validate_population_size

        validate_population_size(args.population)
    if args.from_bags and args.study:
        raise UsageError("--from-bags: not with --study (the study runs the offline engine, "
                         "it reads no bags)")
    if args.from_bags and args.duration is not None:
        raise UsageError("--from-bags: not with --duration (the bags' runs fix the duration)")
    params_files = tuple(args.params_file)
    if args.from_bags and params_files:
        raise UsageError("--from-bags: not with --params-file (the bags' runs fix the "
                         "parameters)")
    if args.duration is not None:
        load_scenario("paper_nominal", {"exo_trajectory": {"duration": args.duration}},
                      params_files=params_files)
        onset = paper.latest_disturbance_start(params_files)
        shortest = onset + paper.RESPONSE_WINDOW
        if args.duration < shortest:
            raise UsageError(f"--duration: expected at least {shortest:g} s (the disturbances "
                             f"act from {onset:g} s and their effect is measured over "
                             f"{paper.RESPONSE_WINDOW:g} s), got {args.duration:g}")
    if args.study:
        from exo_analysis import study

        full = load_scenario("paper_nominal", params_files=params_files).trajectory.duration
        if args.out is None and args.duration not in (None, full):
            raise UsageError(f"--duration {args.duration:g} with --study: the project's "
                             f"{study.DOCUMENT.name} is the {full:g} s study; give --out DIR")
        if args.out is None and params_files:
            raise UsageError("--params-file with --study: the project's "
                             f"{study.DOCUMENT.name} is the study of the shipped parameters; "
                             "give --out DIR")
        path = study.DOCUMENT if args.out is None else args.out / study.DOCUMENT.name
        outcomes = study.sweep(study.all_choices(), args.duration,
                               progress=lambda line: print(line, flush=True),
                               params_files=params_files)
        print(f"wrote {study.write_study(path, outcomes, args.duration, params_files)}")
        return 0

    def progress(number, total, name, document):
        t = document["timing"]
        print(f"[{number:2d}/{total}] {name}: {document['samples']} samples, "
              f"{t['real_time_factor']:.2f}x real time, RMSE hip "
              f"{document['joints']['hip']['rmse']:.4g} knee "
              f"{document['joints']['knee']['rmse']:.4g} rad", flush=True)

    out = args.out or Path("results") / "paper"
    bags = (paper.recorded_bags(out) if args.from_bags
            else paper.run_all(out, args.duration, progress, params_files))
    results, series = paper.summarise(bags)
    reports = paper.stability_reports(series)
    limits = load_scenario("paper_nominal", params_files=params_files).trajectory.limits
    tables = paper.load_paper_tables()
    # the population's runs as long as the graph's (so --from-bags gives the same report)
    duration = next(iter(series.values())).parameters["exo_trajectory"]["duration"]
    sections = _population_section(args, out, duration)
    report = report_md.write_report(out, results, series, reports, tables, limits,
                                    params_files, sections)
    for label, scenarios in (("paper-matching (the reproduction)", paper.PAPER_MATCH),
                             ("stable defaults", paper.PAPER),
                             ("stride (our extension)", paper.STRIDE)):
        for verdict in paper.verdicts(results, tables["claims"], scenarios):
            print(f"{label}: claim: {verdict.claim}: {verdict.finding.value}")
        for scenario in scenarios.scenarios:
            for law in paper.LAWS:
                print(f"{label}: stability: {scenario} {paper.LAW_NAMES[law]}: "
                      f"{report_md.describe_stability(reports[(scenario, law)])}")
    print(f"report: {report}")
    return 0


def _population_section(args, out: Path, duration: float) -> list[str]:
    """exo paper's population section, runs of ``duration`` s (markdown lines; none with
    --population 0)."""
    from exo_population import comparison

    size = comparison.POPULATION if args.population is None else args.population
    if size == 0:
        return []
    found = comparison.compare(size=size, duration=duration,
                               progress=lambda line: print(line, flush=True))
    figure = comparison.figure(found, out / "figures" / "population.png")
    return comparison.markdown(found, figure.relative_to(out).as_posix())


def _stability(args) -> int:
    from exo_analysis import plots, stability

    scenario = load_scenario(args.scenario, params_files=tuple(args.params_file))
    law = args.controller or scenario.controller.controller_type
    out = output_folder(args.out or Path("results") / "stability" / f"{scenario.name}_{law}")
    every = stability.DEFAULT_EVERY if args.every is None else args.every
    report = stability.analyse(scenario, law, every,
                               progress=_print_progress if sys.stderr.isatty() else None)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    radius, at, _ = report.largest
    print(f"{scenario.name}  {law}  dt {report.dt:g} s: {report.verdict()}; largest |z| "
          f"{radius:.5f} at t = {at:.3f} s ({len(report.times)} times analysed)")
    print(f"analysed: {report.analysed}")
    for interval in report.intervals:
        print(f"unstable {interval.describe()}")
    path = out / "stability.json"
    path.write_text(json.dumps(report.as_json(), indent=1) + "\n", encoding="utf-8")
    print(f"wrote {path}")
    print(f"wrote {plots.spectral_radius(report, out / 'stability.png')}")
    return 0 if report.stable else RUN_FAILED


def _compare(args) -> int:
    import time

    from exo_analysis import compare

    out = output_folder(args.out or Path("results") / "compare")
    start = time.perf_counter()
    rows = compare.compare(params_files=tuple(args.params_file),
                           progress=lambda line: print(line, flush=True))
    seconds = time.perf_counter() - start
    print("\n".join(compare.table(rows)))
    for path in compare.write(out, rows, seconds):
        print(f"wrote {path}")
    return 0


def _plot(args) -> int:
    from exo_analysis import motion, plots
    from exo_analysis.series import read_series

    series = read_series(args.bag)
    bag = args.bag.resolve()
    out = args.out or bag.parent / f"{bag.name}_figures"
    for path in (*plots.run_figures(series, out), *motion.run_pictures(series, out)):
        print(f"wrote {path}")
    return 0


def _scenarios(_args) -> int:
    names = list_scenarios()
    if not names:
        raise UsageError(f"no scenarios in {config_dir() / 'scenarios'}")
    width = max(len(n) for n in names)
    for name in names:
        print(f"{name.ljust(width)}  {describe(name)}")
    return 0


def _urdf(args) -> int:
    from exo_sim.robot import scenario_robot_description

    print(scenario_robot_description(load_scenario(args.scenario,
                                                   params_files=tuple(args.params_file))),
          end="")
    return 0


def _bench(args) -> int:
    from exo_bench import suite as bench

    return bench.main(args.quick, args.out, args.try_events_executor)


def _interrupt(signum, _frame):
    raise KeyboardInterrupt(signal.Signals(signum).name)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    handlers = {"offline": _offline, "run": _run, "bag-metrics": _bag_metrics,
                "paper": _paper, "stability": _stability, "compare": _compare, "plot": _plot,
                "scenarios": _scenarios, "urdf": _urdf, "bench": _bench, "sweep": sweep_command.run,
                "tune": tune_command.run}
    # SIGTERM stops a run as Ctrl-C does: every child is stopped on the way out
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        return handlers[args.command](args)
    except UsageError as err:
        print(f"exo: error: {err}", file=sys.stderr)
        return USAGE_ERROR
    except ExoError as err:  # a run that failed; any other exception is a bug: traceback
        print(f"exo: error: {err}", file=sys.stderr)
        return RUN_FAILED
    except BrokenPipeError:
        # the reader of our output went away (`exo scenarios | head`): not an error of ours;
        # stdout goes to /dev/null so that the interpreter's final flush stays quiet
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return RUN_FAILED
    except KeyboardInterrupt as stop:
        name = stop.args[0] if stop.args else "SIGINT"
        print(f"\nexo: interrupted ({name}); every process of the run was stopped",
              file=sys.stderr)
        return 128 + signal.Signals[name]  # the shell's convention: 130, 143


if __name__ == "__main__":
    sys.exit(main())
