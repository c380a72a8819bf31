"""``exo bench``: the speed figures of exo-adrc, each beside its goal and its floor.

* offline: one 8 s paper run at 1 kHz (median of repeats) against the numpy
  floor (:mod:`exo_bench.numpy_floor`, the same loop with numpy arrays per tick);
* batch: the batch engine's runs/s on a patient population, beside the offline
  engine's, on the paper's ideal leg and on the realistic one (:mod:`exo_bench.batch`);
* ping-pong: raw publish/subscribe round trips between two processes
  (:mod:`exo_bench.pingpong`), rclpy's executor and the HotPath wait loop,
  free-running and paced at 1 kHz; with ``try_events_executor`` also
  rclpy.experimental.EventsExecutor, in a subprocess with a hard timeout;
* lockstep graph: real-time factor of the paper run with recording off and on,
  against the ceiling the free-running ping-pong sets (:func:`lockstep_ceiling`);
* start-up: process start to connected graph, over every graph run, against the
  ping-pong's echo process start to connection;
* realtime graph, recording: achieved rate, the plant's schedule (tick gaps,
  ticks caught up), state-to-command latency (against the round-trip time of
  the paced ping-pong, its floor), stale-command ticks (against the ping-pong's pongs
  back after the next ping), samples not published, published and not recorded, and
  lost by the metrics node.

Where SCHED_FIFO is permitted, the HotPath ping-pongs (free-running and paced),
the lockstep and the realtime runs are each measured under normal scheduling and
under SCHED_FIFO (the executor ping-pong, a reference, under normal scheduling
only), and every figure is paired with the floor measured under its own
scheduling. The document
(``--out FILE``) is JSON with the layout :data:`SCHEMA`; the table goes to stdout
and one progress line per measurement to stderr.
"""
from __future__ import annotations

import json
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from exo_bringup.orchestrator import GraphError, RunRequest, run_graph
from exo_bringup.recorder import PER_SAMPLE_TOPICS
from exo_bringup.request import DEFAULT_RT_PRIORITY, default_rt_priority

from .batch import bench_batch
from .batch import table_rows as batch_rows
from .pingpong import HOPS_PER_ROUND_TRIP

SCHEMA = "exo-bench/3"
SCENARIO = "paper_match_nominal"  # the paper's SISO form: what the numpy floor implements
CONTROLLER = "pd_adrc"
PACED_PERIOD = 0.001  # s between pings of the paced ping-pong: the plant's dt
GOALS = {"offline_run_s": 0.05, "lockstep_real_time_factor": 5.0,
         "realtime_latency_p99_ms": 0.3,
         # no missed tick of the plant's schedule: no sample integrated over a period late
         "realtime_catch_up_ticks": 0,
         "realtime_lost_samples": 0, "startup_s": 2.0,
         # against the floors measured in the same run (issue 13)
         "realtime_latency_p99_over_floor": 1.5, "realtime_stale_over_floor": 2.0,
         "lockstep_fraction_of_ceiling": 0.7, "lockstep_recording_fraction_of_ceiling": 0.6}
# One lockstep sample is one handshake over these topics: the plant publishes
# /joint_states, the controller answers on /joint_command. The reference is sent
# ahead in chunks and waits for no one, so it is not a hop.
LOCKSTEP_HANDSHAKE = ("/joint_states", "/joint_command")
HOPS_PER_SAMPLE = len(LOCKSTEP_HANDSHAKE)
# s beyond the measured seconds before the EventsExecutor ping-pong counts as hung: start-up
# and connection (about 1 s), warm-up, the ping-pong's own 5 s stop margin, and 5 s for an
# echo process that ignores SIGTERM
EVENTS_EXECUTOR_SLACK = 20.0
# the ping-pongs bench_pingpong measures (the SCHED_FIFO ones where permitted); each times
# its echo's start-up too, the start-up floor
MEASURED_PINGPONGS = ("executor", "hot_path", "paced", "hot_path_sched_fifo",
                      "paced_sched_fifo")


@dataclass(frozen=True)
class Plan:
    offline_repeats: int
    floor_repeats: int
    graph_duration: float
    graph_repeats: int
    realtime_duration: float
    pingpong_seconds: float
    batch_legs: int


FULL = Plan(offline_repeats=7, floor_repeats=3, graph_duration=8.0, graph_repeats=3,
            realtime_duration=8.0, pingpong_seconds=5.0, batch_legs=10_000)
QUICK = Plan(offline_repeats=5, floor_repeats=1, graph_duration=3.0, graph_repeats=1,
             realtime_duration=3.0, pingpong_seconds=2.0, batch_legs=1_000)


def lockstep_ceiling(round_trips_per_s: float, samples_per_s: float) -> float:
    """The real-time factor of a lockstep graph whose every hop costs a ping-pong hop."""
    return round_trips_per_s * HOPS_PER_ROUND_TRIP / HOPS_PER_SAMPLE / samples_per_s


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def _spread(values: list[float]) -> dict[str, float]:
    return {"median": statistics.median(values), "min": min(values), "max": max(values),
            "values": values}


def _version(distribution: str) -> str | None:
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return None


def machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "machine": platform.machine(),
            "system": f"{platform.system()} {platform.release()}",
            "python": platform.python_version(), "numpy": _version("numpy"),
            "rclpy": _version("ros-jazzy-rclpy"), "rmw": "rmw_fastrtps_cpp",
            "rmw_fastrtps_cpp": _version("ros-jazzy-rmw-fastrtps-cpp")}


def bench_offline(plan: Plan, say) -> dict:
    import time

    from exo_sim.offline import run_offline
    from exo_sim.scenario import load_scenario

    from .numpy_floor import run_numpy_floor

    scenario = load_scenario(SCENARIO)
    run_offline(scenario, CONTROLLER)  # warm-up
    walls, totals = [], []
    for _ in range(plan.offline_repeats):
        start = time.perf_counter()
        result = run_offline(scenario, CONTROLLER)
        totals.append(time.perf_counter() - start)
        walls.append(result.wall_time)
    samples = result.samples
    run_numpy_floor(scenario)  # warm-up, as the engine had
    floor_walls = [run_numpy_floor(scenario)[1] for _ in range(plan.floor_repeats)]
    run_s, floor_s = statistics.median(walls), statistics.median(floor_walls)
    say(f"offline: {run_s * 1e3:.1f} ms per {result.duration:g} s run; numpy floor "
        f"{floor_s * 1e3:.0f} ms")
    return {"scenario": SCENARIO, "controller": CONTROLLER, "duration_s": result.duration,
            "samples": samples, "repeats": plan.offline_repeats,
            "run_s": _spread(walls), "run_with_setup_s": _spread(totals),
            "ticks_per_s": samples / run_s, "us_per_tick": run_s / samples * 1e6,
            "goal_run_s": GOALS["offline_run_s"], "meets_goal": run_s <= GOALS["offline_run_s"],
            "floor": {"name": "numpy arrays per tick (exo_bench.numpy_floor)",
                      "repeats": plan.floor_repeats, "run_s": _spread(floor_walls),
                      "ticks_per_s": samples / floor_s},
            "speedup_over_floor": floor_s / run_s}


def bench_pingpong(plan: Plan, fifo_priority: int, say) -> dict:
    """Free-running on both loops (the lockstep ceiling: plant and controller use the hot
    path) and paced at the plant's dt (the realtime latency floor), under normal
    scheduling and, with ``fifo_priority``, the hot path under SCHED_FIFO too."""
    from .pingpong import measure

    runs = [("executor", "executor", None, 0), ("hot_path", "hot_path", None, 0),
            ("paced", "hot_path", PACED_PERIOD, 0)]
    if fifo_priority:
        runs += [("hot_path_sched_fifo", "hot_path", None, fifo_priority),
                 ("paced_sched_fifo", "hot_path", PACED_PERIOD, fifo_priority)]
    results = {}
    for key, loop, period, priority in runs:
        figures = results[key] = measure(plan.pingpong_seconds, loop, period=period,
                                         priority=priority)
        rtt = figures["rtt_us"]
        if period is None:
            say(f"ping-pong ({key}): {figures['round_trips_per_s']:,.0f} round trips/s, "
                f"p50 {rtt['p50']:.0f} us")
        else:
            say(f"ping-pong ({key}, one per {period * 1e3:g} ms): rtt p50/p99 "
                f"{rtt['p50']:.0f}/{rtt['p99']:.0f} us, {figures['late']} over a period, "
                f"{figures['late_by_schedule']} back after the next ping")
    return results


def measure_in_subprocess(command: list[str], timeout: float) -> dict:
    """Run a measuring ``command`` that prints its figures as JSON: {"outcome": "ran",
    **figures}, or the outcome alone if it failed or outlived ``timeout``."""
    # its own session, so a hang is ended together with the processes it started
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, start_new_session=True)
    try:
        stdout, stderr = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.communicate()
        return {"outcome": f"hung after {timeout:g} s"}
    if process.returncode != 0:
        last = (stderr.strip().splitlines() or ["no output"])[-1]
        return {"outcome": f"failed with status {process.returncode}: {last}"}
    return {"outcome": "ran", **json.loads(stdout)}


def bench_events_executor(plan: Plan, say) -> dict:
    """The free-running ping-pong with rclpy.experimental.EventsExecutor at both ends."""
    timeout = plan.pingpong_seconds + EVENTS_EXECUTOR_SLACK
    result = measure_in_subprocess(
        [sys.executable, "-m", "exo_bench.pingpong", "--measure", str(plan.pingpong_seconds),
         "--loop", "events_executor"], timeout)
    rate = (f", {result['round_trips_per_s']:,.0f} round trips/s"
            if "round_trips_per_s" in result else "")
    say(f"ping-pong (events_executor): {result['outcome']}{rate}")
    return result


def bench_graph(plan: Plan, pingpong: dict, fifo_priority: int, say,
                workdir: Path) -> tuple[dict, dict, dict]:
    """(lockstep, startup, realtime) sections; the SCHED_FIFO runs with ``fifo_priority``."""
    from exo_sim.scenario import load_scenario

    scenario = load_scenario(SCENARIO)
    samples_per_s = 1.0 / scenario.plant.dt
    startups = []
    lockstep = {"scenario": SCENARIO, "controller": CONTROLLER,
                "duration_s": plan.graph_duration, "repeats": plan.graph_repeats,
                "hops_per_sample": HOPS_PER_SAMPLE}
    # exo run's default scheduling for lockstep (normal), then SCHED_FIFO where permitted;
    # each against the free-running hot-path ping-pong under the same scheduling
    variants = [("no_recording", False, 0, "hot_path"), ("recording", True, 0, "hot_path")]
    if fifo_priority:
        variants.append(("sched_fifo", False, fifo_priority, "hot_path_sched_fifo"))
    for key, recording, priority, ceiling_from in variants:
        rates, unpublished, unrecorded = [], 0, 0
        for i in range(plan.graph_repeats):
            out = workdir / f"lockstep_{key}_{i}"
            document = run_graph(RunRequest(scenario, CONTROLLER, duration=plan.graph_duration,
                                            out=out, bag=out / "bag" if recording else None,
                                            realtime_priority=priority))
            rates.append(document["timing"]["real_time_factor"])
            startups.append(document["timing"]["startup_s"])
            if document["lost_samples"]:
                raise GraphError(f"lockstep run: exo_metrics lost {document['lost_samples']} "
                                 "samples; the figures would not be of a whole run")
            if recording:
                accounting = sample_accounting(document, document["samples"])
                unpublished += max(item["not_published"] for item in accounting.values())
                unrecorded += max(item["not_recorded"] for item in accounting.values())
        ceiling = lockstep_ceiling(pingpong[ceiling_from]["round_trips_per_s"], samples_per_s)
        spread = _spread(rates)
        lockstep[key] = {"real_time_factor": spread,
                         "realtime_priority": document["timing"]["realtime_priority"],
                         "ceiling_real_time_factor": ceiling,
                         "ceiling_from": f"pingpong.{ceiling_from}",
                         "fraction_of_ceiling": spread["median"] / ceiling}
        goal = GOALS["lockstep_recording_fraction_of_ceiling" if recording
                     else "lockstep_fraction_of_ceiling"]
        lockstep[key].update(goal_fraction_of_ceiling=goal,
                             meets_fraction_goal=spread["median"] / ceiling >= goal)
        if recording:  # over the repeats: samples not published, published and not recorded
            lockstep[key].update(not_published_samples=unpublished,
                                 bag_lost_samples=unrecorded)
        say(f"lockstep, {key.replace('_', ' ')}: {spread['median']:.2f}x real time, "
            f"ceiling {ceiling:.2f}"
            + (f"; not published {unpublished}, not recorded {unrecorded}" if recording else ""))
    rate = lockstep["no_recording"]["real_time_factor"]["median"]
    lockstep.update(goal_real_time_factor=GOALS["lockstep_real_time_factor"],
                    meets_goal=rate >= GOALS["lockstep_real_time_factor"])

    # normal scheduling first (what `exo run` gets where SCHED_FIFO is not permitted)
    realtime, startup_s = _realtime(scenario, plan, workdir / "realtime", 0, pingpong,
                                    "paced", say)
    realtime["meets_floor_goals"] = meets_floor_goals(realtime)
    startups.append(startup_s)
    if fifo_priority:
        realtime["sched_fifo"], startup_s = _realtime(
            scenario, plan, workdir / "realtime_fifo", fifo_priority, pingpong,
            "paced_sched_fifo", say)
        realtime["sched_fifo"]["meets_floor_goals"] = meets_floor_goals(realtime["sched_fifo"])
        startups.append(startup_s)
    # the start-up floor: one rclpy process started and one peer discovered (the
    # ping-pong's echo process, from its start until both of its topics are matched)
    connects = [pingpong[key]["connect_s"] for key in MEASURED_PINGPONGS if key in pingpong]
    spread, floor = _spread(startups), _spread(connects)
    startup = {"runs": len(startups), "startup_s": spread, "goal_s": GOALS["startup_s"],
               "meets_goal": spread["median"] <= GOALS["startup_s"], "floor_s": floor,
               "over_floor": spread["median"] / floor["median"]}
    return lockstep, startup, realtime


def _realtime(scenario, plan: Plan, out: Path, priority: int, pingpong: dict, floor_from: str,
              say) -> tuple[dict, float]:
    """A recorded realtime run's section, and its start-up time."""
    document = run_graph(RunRequest(scenario, CONTROLLER, mode="realtime",
                                    duration=plan.realtime_duration, out=out, bag=out / "bag",
                                    realtime_priority=priority))
    t = document["timing"]
    expected = round(plan.realtime_duration / scenario.plant.dt)
    accounting = sample_accounting(document, expected)
    bag_samples = document["bag_samples"]
    bag_lost = max(item["not_recorded"] for item in accounting.values())
    unpublished = max(item["not_published"] for item in accounting.values())
    metrics_lost = document["lost_samples"]
    latency = t["latency_ms"]
    floor = {key: value / 1e3 for key, value in pingpong[floor_from]["rtt_us"].items()}
    p99_ratio = latency["p99"] / floor["p99"] if latency["p99"] is not None else None
    say(f"realtime ({f'SCHED_FIFO {priority}' if priority else 'normal scheduling'}): "
        f"{t['achieved_rate_hz']:.1f} Hz, tick gap p99 {_ms(t['tick_gap_ms']['p99'])} ms, "
        f"{t['catch_up_ticks']} caught up, latency p99 {_ms(latency['p99'])} ms, "
        f"{t['stale_command_ticks']} stale-command ticks, not published {unpublished}, "
        f"published and not recorded {bag_lost}, lost by the metrics node {metrics_lost}")
    return {
        "scenario": SCENARIO, "controller": CONTROLLER, "duration_s": plan.realtime_duration,
        "recording": True, "realtime_priority": priority,
        "achieved_rate_hz": t["achieved_rate_hz"],
        # the plant's own schedule: gaps between ticks, how late each tick came after its
        # sample's due time, samples integrated over a period late (its missed ticks,
        # caught up) and wake-ups over 1.5 periods apart
        "tick_gap_ms": t["tick_gap_ms"], "tick_lateness_ms": t["tick_lateness_ms"],
        "catch_up_ticks": t["catch_up_ticks"], "late_ticks": t["late_ticks"],
        "latency_ms": latency,
        # state out and command back: one round trip at the plant's pace, same scheduling
        "latency_floor_ms": floor, "latency_floor_from": f"pingpong.{floor_from}",
        "latency_p99_over_floor_p99": p99_ratio,
        # ticks that applied an older command because the one for their sample came late:
        # the command missed its tick, the schedule did not
        "stale_command_ticks": t["stale_command_ticks"],
        "stale_command_share": t["stale_command_ticks"] / expected,
        # the floor: pongs back after the next ping went out, in the paced ping-pong
        "stale_floor_share": pingpong[floor_from]["late_by_schedule"]
        / pingpong[floor_from]["pings"],
        "commands_missed_tick": t["commands_missed_tick"],
        "expected_samples": expected, "metrics_lost_samples": metrics_lost,
        # per per-sample topic: the run's samples, how many its node did not publish and
        # how many it published that the bag does not hold
        "samples": accounting, "not_published_samples": unpublished,
        "bag_samples": bag_samples, "bag_lost_samples": bag_lost,
        "goal_latency_p99_over_floor": GOALS["realtime_latency_p99_over_floor"],
        "goal_stale_over_floor": GOALS["realtime_stale_over_floor"],
        "goal_latency_p99_ms": GOALS["realtime_latency_p99_ms"],
        "goal_catch_up_ticks": GOALS["realtime_catch_up_ticks"],
        "goal_lost_samples": GOALS["realtime_lost_samples"],
        "meets_goal": (latency["p99"] is not None
                       and latency["p99"] <= GOALS["realtime_latency_p99_ms"]
                       and t["catch_up_ticks"] <= GOALS["realtime_catch_up_ticks"]
                       and max(metrics_lost, bag_lost, unpublished)
                       <= GOALS["realtime_lost_samples"]),
    }, t["startup_s"]


def meets_floor_goals(run: dict) -> bool:
    """A realtime run's latency p99 and stale-command share within their goals' multiples
    of the paced ping-pong's, measured in the same bench."""
    floor_share = run["stale_floor_share"]
    return (run["latency_p99_over_floor_p99"] is not None
            and run["latency_p99_over_floor_p99"] <= run["goal_latency_p99_over_floor"]
            and run["stale_command_share"] <= run["goal_stale_over_floor"] * floor_share)


def sample_accounting(document: dict, expected: int) -> dict[str, dict[str, int]]:
    """Per per-sample topic of a recorded run's metrics.json: the run's ``expected``
    samples, those the node did not publish (a controller that skipped a state, say; after
    a safety fault the controller publishes no observer state) and those it published
    that the bag does not hold."""
    published, recorded = document["published_samples"], document["bag_samples"]
    return {topic: {"expected": expected, "published": published[topic],
                    "recorded": recorded[topic],
                    "not_published": expected - published[topic],
                    "not_recorded": published[topic] - recorded[topic]}
            for topic in PER_SAMPLE_TOPICS}


def run_bench(quick: bool, try_events_executor: bool = False, say=lambda line: None) -> dict:
    """Every measurement of ``exo bench``; the JSON document."""
    plan = QUICK if quick else FULL
    # decided once: a SCHED_FIFO run that then fails is a failure, not a refusal
    fifo_priority = default_rt_priority()
    if not fifo_priority:
        say(f"SCHED_FIFO {DEFAULT_RT_PRIORITY} is not permitted here (it needs root, "
            "CAP_SYS_NICE or RLIMIT_RTPRIO): normal scheduling only")
    document = {"schema": SCHEMA, "quick": quick, "machine": machine(),
                "plan": plan.__dict__, "goals": GOALS,
                "sched_fifo_permitted": bool(fifo_priority),
                "sched_fifo_priority": DEFAULT_RT_PRIORITY}
    document["offline"] = bench_offline(plan, say)
    document["batch"] = bench_batch(plan.batch_legs, CONTROLLER, plan.offline_repeats, say)
    document["pingpong"] = bench_pingpong(plan, fifo_priority, say)
    with tempfile.TemporaryDirectory(prefix="exo-bench-") as tmp:
        lockstep, startup, realtime = bench_graph(plan, document["pingpong"], fifo_priority,
                                                  say, Path(tmp))
    document.update(lockstep=lockstep, startup=startup, realtime=realtime)
    if try_events_executor:
        document["pingpong"]["events_executor"] = bench_events_executor(plan, say)
    return document


def _rtt_ms(figures: dict) -> str:
    return f"{figures['rtt_us']['p50'] / 1e3:.3f}/{figures['rtt_us']['p99'] / 1e3:.3f}"


def table(document: dict) -> str:
    """The figures, goals, floors and ratios as an aligned text table."""
    off, pp = document["offline"], document["pingpong"]
    ls, st, rt = document["lockstep"], document["startup"], document["realtime"]
    fifo = f"SCHED_FIFO {document['sched_fifo_priority']}"
    rows = [
        ("figure", "ours", "goal", "floor / ceiling", "ratio"),
        (f"offline {off['duration_s']:g} s run, s", f"{off['run_s']['median']:.4f}",
         f"<= {off['goal_run_s']:g}",
         f"numpy {off['floor']['run_s']['median']:.3f}",
         f"{off['speedup_over_floor']:.1f}x faster"),
        ("offline ticks/s", f"{off['ticks_per_s']:,.0f}", "",
         f"numpy {off['floor']['ticks_per_s']:,.0f}", ""),
        *batch_rows(document["batch"]),
        ("ping-pong round trips/s (executor)", f"{pp['executor']['round_trips_per_s']:,.0f}",
         "", "", ""),
        ("ping-pong round trips/s (hot path)", f"{pp['hot_path']['round_trips_per_s']:,.0f}",
         "", "", ""),
    ]
    if "hot_path_sched_fifo" in pp:
        rows.append((f"ping-pong round trips/s (hot path, {fifo})",
                     f"{pp['hot_path_sched_fifo']['round_trips_per_s']:,.0f}", "", "", ""))
    for key, label in (("paced", ""), ("paced_sched_fifo", f", {fifo}")):
        if key in pp:
            rows.append((f"ping-pong paced at 1 kHz{label}: rtt p50/p99, ms",
                         _rtt_ms(pp[key]), "", "",
                         f"{pp[key]['late']} of {pp[key]['pings']} over 1 ms, "
                         f"{pp[key]['late_by_schedule']} after the next ping"))
    if "events_executor" in pp:
        events = pp["events_executor"]
        rows.append(("ping-pong round trips/s (EventsExecutor)",
                     f"{events['round_trips_per_s']:,.0f}" if "round_trips_per_s" in events
                     else events["outcome"], "", "", ""))
    for key, label in (("no_recording", ""), ("recording", ", recording"),
                       ("sched_fifo", f", {fifo}")):
        if key in ls:
            run = ls[key]
            goals = [f">= {ls['goal_real_time_factor']:g}"] if key == "no_recording" else []
            if "goal_fraction_of_ceiling" in run:
                goals.append(f"{run['goal_fraction_of_ceiling']:.0%} of ceiling")
            rows.append((f"lockstep real-time factor{label}",
                         f"{run['real_time_factor']['median']:.2f}", "; ".join(goals),
                         f"ceiling {run['ceiling_real_time_factor']:.2f}",
                         f"{run['fraction_of_ceiling']:.0%} of ceiling"))
            if "bag_lost_samples" in run:
                rows.append((f"lockstep{label}: samples not published/not recorded",
                             f"{run['not_published_samples']}/{run['bag_lost_samples']}",
                             "0/0", "", f"over {ls['repeats']} runs"))
    rows.append(("start-up to connected graph, s", f"{st['startup_s']['median']:.2f}",
                 f"<= {st['goal_s']:g}", f"ping-pong connect {st['floor_s']['median']:.2f}",
                 f"{st['over_floor']:.1f}x floor, max {st['startup_s']['max']:.2f}"))
    for label, run in (("realtime, normal scheduling", rt),
                       (f"realtime, {fifo}", rt.get("sched_fifo"))):
        if run is None:
            continue
        latency, floor = run["latency_ms"], run["latency_floor_ms"]
        ratio = run["latency_p99_over_floor_p99"]
        rows += [
            (f"{label}: rate, Hz", f"{run['achieved_rate_hz']:.1f}", "1000", "", ""),
            (f"{label}: tick gap p99, ms", _ms(run["tick_gap_ms"]["p99"]), "", "",
             f"{run['late_ticks']} gaps over 1.5 ms"),
            (f"{label}: ticks caught up (schedule misses)", f"{run['catch_up_ticks']}",
             f"{run['goal_catch_up_ticks']}", "", ""),
            (f"{label}: latency p50/p99/max, ms",
             f"{_ms(latency['p50'])}/{_ms(latency['p99'])}/{_ms(latency['max'])}",
             f"p99 <= {run['goal_latency_p99_ms']:g} ms; "
             f"<= {run['goal_latency_p99_over_floor']:g}x floor",
             f"rtt {_ms(floor['p50'])}/{_ms(floor['p99'])}",
             f"p99 {ratio:.1f}x rtt p99" if ratio is not None else ""),
            (f"{label}: stale-command ticks", f"{run['stale_command_ticks']}",
             f"<= {run['goal_stale_over_floor']:g}x floor",
             f"ping-pong {run['stale_floor_share']:.2%}",
             f"{run['stale_command_share']:.2%} of ticks, "
             + (f"{run['stale_command_share'] / run['stale_floor_share']:.1f}x floor"
                if run["stale_floor_share"] else "floor 0")),
            (f"{label}: samples not published/not recorded/lost by metrics",
             f"{run['not_published_samples']}/{run['bag_lost_samples']}/"
             f"{run['metrics_lost_samples']}",
             f"0/{run['goal_lost_samples']}/{run['goal_lost_samples']}", "",
             f"bag {min(run['bag_samples'].values())} of {run['expected_samples']}"),
        ]
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True))
             .rstrip() for row in rows]
    if not document["sched_fifo_permitted"]:
        lines.append(f"{fifo} is not permitted here: its runs were left out")
    m = document["machine"]
    lines.append(f"machine: {m['cpu']}, {m['cores']} cores, {m['system']}, Python "
                 f"{m['python']}, rclpy {m['rclpy']} on {m['rmw']}"
                 + (" (quick)" if document["quick"] else ""))
    return "\n".join(lines)


def main(quick: bool, out: Path | None, try_events_executor: bool = False) -> int:
    def say(line: str) -> None:
        print(f"bench: {line}", file=sys.stderr, flush=True)

    document = run_bench(quick, try_events_executor, say)
    print(table(document))
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(document, indent=2) + "\n")
        print(f"wrote {out}")
    return 0
