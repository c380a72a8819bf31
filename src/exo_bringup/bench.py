"""``exo bench``: the speed figures of exo-adrc, each beside its goal and its floor.

* offline: one 8 s paper run at 1 kHz (median of repeats) against the numpy
  floor (:mod:`exo_bringup.floors`, the same loop with numpy arrays per tick);
* ping-pong: raw publish/subscribe round trips between two processes
  (:mod:`exo_bringup.pingpong`), rclpy's executor and the HotPath wait loop;
* lockstep graph: real-time factor of the paper run with recording off and on,
  against the ceiling the ping-pong sets (one lockstep sample is one round
  trip of two hops);
* start-up: process start to connected graph, over every graph run;
* realtime graph: achieved rate, state-to-command latency (against the
  round-trip time of a ping-pong paced at 1 kHz, its floor), ticks without a
  fresh command; a second run under SCHED_FIFO where that is permitted.

The document (``--out FILE``) is JSON with the layout :data:`SCHEMA`; the
table goes to stdout and one progress line per measurement to stderr.
"""
from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import tempfile
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from .orchestrator import (
    DEFAULT_RT_PRIORITY,
    GraphError,
    RunRequest,
    default_rt_priority,
    run_graph,
)

SCHEMA = "exo-bench/1"
SCENARIO = "paper_nominal"
CONTROLLER = "pd_adrc"
PACED_PERIOD = 0.001  # s between pings of the paced ping-pong: the plant's dt
GOALS = {"offline_run_s": 0.05, "lockstep_real_time_factor": 5.0,
         "realtime_latency_p99_ms": 0.3, "realtime_missed_ticks": 0, "startup_s": 2.0}


@dataclass(frozen=True)
class Plan:
    offline_repeats: int
    floor_repeats: int
    graph_duration: float
    graph_repeats: int
    realtime_duration: float
    pingpong_seconds: float


FULL = Plan(offline_repeats=7, floor_repeats=3, graph_duration=8.0, graph_repeats=3,
            realtime_duration=8.0, pingpong_seconds=5.0)
QUICK = Plan(offline_repeats=5, floor_repeats=1, graph_duration=3.0, graph_repeats=1,
             realtime_duration=3.0, pingpong_seconds=2.0)


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def _scheduling(section: dict) -> str:
    priority = section["realtime_priority"]
    return f", SCHED_FIFO {priority}" if priority else ""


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

    from .floors import run_numpy_floor
    from .offline import run_offline
    from .scenario import load_scenario

    scenario = load_scenario(SCENARIO)
    run_offline(scenario, CONTROLLER)  # warm-up
    walls, totals = [], []
    for _ in range(plan.offline_repeats):
        start = time.perf_counter()
        result = run_offline(scenario, CONTROLLER)
        totals.append(time.perf_counter() - start)
        walls.append(result.wall_time)
    samples = result.samples
    floor_walls = [run_numpy_floor(scenario)[1] for _ in range(plan.floor_repeats)]
    run_s, floor_s = statistics.median(walls), statistics.median(floor_walls)
    say(f"offline: {run_s * 1e3:.1f} ms per {result.duration:g} s run; numpy floor "
        f"{floor_s * 1e3:.0f} ms")
    return {"scenario": SCENARIO, "controller": CONTROLLER, "duration_s": result.duration,
            "samples": samples, "repeats": plan.offline_repeats,
            "run_s": _spread(walls), "run_with_setup_s": _spread(totals),
            "ticks_per_s": samples / run_s, "us_per_tick": run_s / samples * 1e6,
            "goal_run_s": GOALS["offline_run_s"], "meets_goal": run_s <= GOALS["offline_run_s"],
            "floor": {"name": "numpy arrays per tick (exo_bringup.floors)",
                      "repeats": plan.floor_repeats, "run_s": _spread(floor_walls),
                      "ticks_per_s": samples / floor_s},
            "speedup_over_floor": floor_s / run_s}


def bench_pingpong(plan: Plan, say) -> dict:
    from .pingpong import measure

    # each under the scheduling exo run gives the plant and the controller by default:
    # normal in lockstep (the free-running floor), SCHED_FIFO where permitted in realtime
    results = {}
    for hot_path in (False, True):
        figures = measure(plan.pingpong_seconds, hot_path)
        results[figures["variant"]] = figures
        say(f"ping-pong ({figures['variant']}): {figures['round_trips_per_s']:,.0f} round "
            f"trips/s, p50 {figures['rtt_us']['p50']:.0f} us")
    # one ping per period, as the realtime plant publishes: the floor of its latency
    paced = measure(plan.pingpong_seconds, True, period=PACED_PERIOD,
                    priority=default_rt_priority())
    results["paced"] = paced
    say(f"ping-pong (paced at {PACED_PERIOD * 1e3:g} ms): rtt p50/p99 "
        f"{paced['rtt_us']['p50']:.0f}/{paced['rtt_us']['p99']:.0f} us, {paced['late']} late")
    return results


def bench_graph(plan: Plan, pingpong: dict, say, workdir: Path) -> tuple[dict, dict, dict]:
    """(lockstep, startup, realtime) sections."""
    from .scenario import load_scenario

    scenario = load_scenario(SCENARIO)
    samples_per_sim_s = 1.0 / scenario.plant.dt
    startups = []
    lockstep = {"scenario": SCENARIO, "controller": CONTROLLER,
                "duration_s": plan.graph_duration, "repeats": plan.graph_repeats}
    # exo run's default scheduling for lockstep (normal), then SCHED_FIFO where permitted
    variants = [("no_recording", False, None), ("recording", True, None)]
    if default_rt_priority():
        variants.append(("sched_fifo", False, DEFAULT_RT_PRIORITY))
    for key, recording, priority in variants:
        rates = []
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
        lockstep[key] = {"real_time_factor": _spread(rates),
                         "realtime_priority": document["timing"]["realtime_priority"]}
        say(f"lockstep, {key.replace('_', ' ')}: {statistics.median(rates):.2f}x real time")
    best = max(pingpong[v]["round_trips_per_s"] for v in ("executor", "hot_path"))
    ceiling = best / samples_per_sim_s  # one sample = one round trip of two hops
    rate = lockstep["no_recording"]["real_time_factor"]["median"]
    lockstep.update({
        "goal_real_time_factor": GOALS["lockstep_real_time_factor"],
        "meets_goal": rate >= GOALS["lockstep_real_time_factor"],
        "ceiling_real_time_factor": ceiling, "hops_per_sample": 2,
        "fraction_of_ceiling": rate / ceiling,
        "fraction_of_ceiling_recording":
            lockstep["recording"]["real_time_factor"]["median"] / ceiling})

    rtt_ms = {k: v / 1e3 for k, v in pingpong["paced"]["rtt_us"].items()}
    # normal scheduling first (what `exo run` gets where SCHED_FIFO is not permitted)
    realtime = _realtime(scenario, plan, workdir / "realtime", 0, rtt_ms, startups, say)
    try:
        realtime["sched_fifo"] = _realtime(scenario, plan, workdir / "realtime_fifo",
                                           DEFAULT_RT_PRIORITY, rtt_ms, startups, say)
    except GraphError as err:  # not permitted here (needs root, CAP_SYS_NICE or RLIMIT_RTPRIO)
        realtime["sched_fifo"] = {"realtime_priority": DEFAULT_RT_PRIORITY, "refused": str(err)}
        say(f"realtime (SCHED_FIFO {DEFAULT_RT_PRIORITY}): refused: {err}")
    startup = {"runs": len(startups), "startup_s": _spread(startups),
               "goal_s": GOALS["startup_s"],
               "meets_goal": statistics.median(startups) <= GOALS["startup_s"]}
    return lockstep, startup, realtime


def _realtime(scenario, plan: Plan, out: Path, priority: int, rtt_ms: dict,
              startups: list, say) -> dict:

    document = run_graph(RunRequest(scenario, CONTROLLER, mode="realtime",
                                    duration=plan.realtime_duration, out=out,
                                    realtime_priority=priority))
    startups.append(document["timing"]["startup_s"])
    t = document["timing"]
    missed = t["stale_command_ticks"]
    p99 = t["latency_ms"]["p99"]
    say(f"realtime ({f'SCHED_FIFO {priority}' if priority else 'normal scheduling'}): "
        f"{t['achieved_rate_hz']:.1f} Hz, latency p99 {_ms(p99)} ms, {missed} missed ticks")
    return {
        "scenario": SCENARIO, "controller": CONTROLLER, "duration_s": plan.realtime_duration,
        "recording": False, "realtime_priority": priority,
        "achieved_rate_hz": t["achieved_rate_hz"],
        "latency_ms": t["latency_ms"], "tick_gap_ms": t["tick_gap_ms"],
        "tick_lateness_ms": t["tick_lateness_ms"], "catch_up_ticks": t["catch_up_ticks"],
        # a tick that applied an older command because the one for its sample was late
        "missed_ticks": missed, "commands_missed_tick": t["commands_missed_tick"],
        "lost_samples": document["lost_samples"],
        "goal_latency_p99_ms": GOALS["realtime_latency_p99_ms"],
        "goal_missed_ticks": GOALS["realtime_missed_ticks"],
        "meets_goal": (p99 is not None and p99 <= GOALS["realtime_latency_p99_ms"]
                       and missed <= GOALS["realtime_missed_ticks"]),
        # state out and command back: one round trip at the plant's pace
        "latency_floor_ms": rtt_ms,
    }


def run_bench(quick: bool, say=lambda line: None) -> dict:
    """Every measurement of ``exo bench``; the JSON document."""
    plan = QUICK if quick else FULL
    document = {"schema": SCHEMA, "quick": quick, "machine": machine(),
                "plan": plan.__dict__, "goals": GOALS}
    document["offline"] = bench_offline(plan, say)
    document["pingpong"] = bench_pingpong(plan, say)
    with tempfile.TemporaryDirectory(prefix="exo-bench-") as tmp:
        lockstep, startup, realtime = bench_graph(plan, document["pingpong"], say, Path(tmp))
    document.update(lockstep=lockstep, startup=startup, realtime=realtime)
    return document


def table(document: dict) -> str:
    """The figures, goals, floors and ratios as an aligned text table."""
    off, pp = document["offline"], document["pingpong"]
    ls, st, rt = document["lockstep"], document["startup"], document["realtime"]
    rtf = ls["no_recording"]["real_time_factor"]["median"]
    rtf_bag = ls["recording"]["real_time_factor"]["median"]
    rows = [
        ("figure", "ours", "goal", "floor / ceiling", "ratio"),
        (f"offline {off['duration_s']:g} s run, s", f"{off['run_s']['median']:.4f}",
         f"<= {off['goal_run_s']:g}",
         f"numpy {off['floor']['run_s']['median']:.3f}",
         f"{off['speedup_over_floor']:.1f}x faster"),
        ("offline ticks/s", f"{off['ticks_per_s']:,.0f}", "",
         f"numpy {off['floor']['ticks_per_s']:,.0f}", ""),
        ("ping-pong round trips/s (executor)", f"{pp['executor']['round_trips_per_s']:,.0f}",
         "", "", ""),
        ("ping-pong round trips/s (hot path)", f"{pp['hot_path']['round_trips_per_s']:,.0f}",
         "", "", ""),
        ("ping-pong paced at 1 kHz: rtt p50/p99, ms",
         f"{pp['paced']['rtt_us']['p50'] / 1e3:.3f}/{pp['paced']['rtt_us']['p99'] / 1e3:.3f}",
         "", "", f"{pp['paced']['late']} of {pp['paced']['pings']} late"),
        (f"lockstep real-time factor{_scheduling(ls['no_recording'])}", f"{rtf:.2f}",
         f">= {ls['goal_real_time_factor']:g}",
         f"ceiling {ls['ceiling_real_time_factor']:.2f}",
         f"{ls['fraction_of_ceiling']:.0%} of ceiling"),
        ("lockstep real-time factor, recording", f"{rtf_bag:.2f}", "",
         f"ceiling {ls['ceiling_real_time_factor']:.2f}",
         f"{ls['fraction_of_ceiling_recording']:.0%} of ceiling"),

        ("start-up to connected graph, s", f"{st['startup_s']['median']:.2f}",
         f"<= {st['goal_s']:g}", "", f"max {st['startup_s']['max']:.2f}"),
    ]
    if "sched_fifo" in ls:  # after the other lockstep rows
        rows.insert(-1, (f"lockstep real-time factor, SCHED_FIFO {DEFAULT_RT_PRIORITY}",
                         f"{ls['sched_fifo']['real_time_factor']['median']:.2f}", "",
                         f"ceiling {ls['ceiling_real_time_factor']:.2f}", ""))
    for label, run in (("realtime, normal scheduling", rt),
                       (f"realtime, SCHED_FIFO {DEFAULT_RT_PRIORITY}", rt["sched_fifo"])):
        if "refused" in run:
            rows.append((f"{label}", "refused", "", "", ""))
            continue
        latency, floor = run["latency_ms"], run["latency_floor_ms"]
        ratio = (f"p99 {latency['p99'] / floor['p99']:.1f}x rtt p99"
                 if latency["p99"] is not None else "")
        rows += [
            (f"{label}: rate, Hz", f"{run['achieved_rate_hz']:.1f}", "1000", "", ""),
            (f"{label}: latency p50/p99/max, ms",
             f"{_ms(latency['p50'])}/{_ms(latency['p99'])}/{_ms(latency['max'])}",
             f"p99 <= {run['goal_latency_p99_ms']:g}",
             f"rtt {_ms(floor['p50'])}/{_ms(floor['p99'])}", ratio),
            (f"{label}: missed ticks", f"{run['missed_ticks']}", f"{run['goal_missed_ticks']}",
             "", f"{run['catch_up_ticks']} caught up"),
        ]
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True))
             .rstrip() for row in rows]
    m = document["machine"]
    lines.append(f"machine: {m['cpu']}, {m['cores']} cores, {m['system']}, Python "
                 f"{m['python']}, rclpy {m['rclpy']} on {m['rmw']}"
                 + (" (quick)" if document["quick"] else ""))
    return "\n".join(lines)


def main(quick: bool, out: Path | None) -> int:
    def say(line: str) -> None:
        print(f"bench: {line}", file=sys.stderr, flush=True)

    document = run_bench(quick, say)
    print(table(document))
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(document, indent=2) + "\n")
        print(f"wrote {out}")
    return 0
