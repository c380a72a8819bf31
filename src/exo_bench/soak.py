"""Soak test (not in the default suite): realtime mode with recording for a long run.

Samples the resident memory of every node process every 10 s, and reports its
growth from the first sample after a warm-up to the end, with the tick
schedule (achieved rate over the first and last tenth, gap p99, missed and
watchdog ticks) and whether the metrics node and the bag lost samples. Then it
checks them (see :func:`checks`), prints each check's outcome and exits 1 with
one line per failed check.
Usage: python -m exo_bench.soak [--duration 600] [--warmup 30] [--rt-priority N]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from exo_bringup.orchestrator import RunRequest, run_graph
from exo_common.realtime import parse_rt_priority
from exo_sim.scenario import load_scenario

from .suite import sample_accounting

NODES = ("exo_plant", "exo_trajectory", "exo_controller", "exo_metrics")
ORCHESTRATOR = "orchestrator (this process, with the recorder)"
MAX_RSS_GROWTH = 0.05      # of the RSS after warm-up, in any process
RATE_TOLERANCE = 0.001     # of the target rate, over the last tenth of the run
# Without drift the last sample is behind its due time by one wake-up's lateness (0.1-0.3
# ms in 600 s soaks, the worst single wake-up in them 17.6 ms); more than the plant's
# command watchdog timeout is more than one late wake-up explains: the schedule lost time.
MAX_FINAL_LAG_S = 0.020


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def node_pids(out: Path) -> dict[str, int]:
    pids = {}
    for node in NODES:
        found = subprocess.run(["pgrep", "-f", f"{node}.node.*{out}"], capture_output=True,
                               text=True).stdout.split()
        if found:
            pids[node] = int(found[0])
    return pids


def rss_growth(series: list[tuple[float, int]], warmup: float) -> tuple[int, int] | None:
    """(RSS at the first sample after ``warmup``, at the last) in KiB; None with fewer than
    two samples after it."""
    after = [rss for when, rss in series if when >= warmup]
    return (after[0], after[-1]) if len(after) >= 2 else None


def checks(document: dict, expected: int, rss: dict[str, list[tuple[float, int]]],
           warmup: float) -> list[tuple[bool, str]]:
    """(passed, one line) per check: RSS growth after warm-up per process, the tick
    schedule's rate over the last tenth and the last sample's lag, samples lost by the
    metrics node and by the bag."""
    t = document["timing"]
    results = []
    for node, series in rss.items():
        growth = rss_growth(series, warmup)
        if growth is None:
            results.append((False, f"{node}: fewer than two RSS samples after the "
                                   f"{warmup:g} s warm-up"))
            continue
        change = (growth[1] - growth[0]) / growth[0]
        results.append((change <= MAX_RSS_GROWTH,
                        f"{node}: RSS grew {change:+.2%} after warm-up (at most "
                        f"{MAX_RSS_GROWTH:.0%})"))
    target, last_tenth = t["target_rate_hz"], t["rate_last_tenth_hz"]
    if last_tenth is None:
        results.append((False, "tick rate over the last tenth: too few ticks to measure"))
    else:
        results.append((abs(last_tenth - target) <= RATE_TOLERANCE * target,
                        f"tick rate over the last tenth {last_tenth:.3f} Hz (within "
                        f"{RATE_TOLERANCE:.1%} of {target:g} Hz)"))
    lag = t["sample_clock_lag_s"]
    results.append((lag is not None and lag <= MAX_FINAL_LAG_S,
                    f"last sample {'-' if lag is None else f'{lag * 1e3:.3f}'} ms after its "
                    f"due time (at most {MAX_FINAL_LAG_S * 1e3:g} ms)"))
    results.append((document["lost_samples"] == 0,
                    f"metrics node lost {document['lost_samples']} samples (none allowed)"))
    for topic, item in sample_accounting(document, expected).items():
        results.append((item["not_published"] == 0 and item["not_recorded"] == 0,
                        f"{topic}: {item['published']} of {expected} samples published, "
                        f"{item['recorded']} of them in the bag (all of both required)"))
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=600.0)
    parser.add_argument("--warmup", type=float, default=30.0)
    parser.add_argument("--rt-priority", type=parse_rt_priority, default=None, metavar="N",
                        help="as exo run's (default: SCHED_FIFO 50 where permitted)")
    args = parser.parse_args()
    samples: dict[str, list[tuple[float, int]]] = {node: [] for node in (*NODES, ORCHESTRATOR)}
    done = threading.Event()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "soak"

        def watch():
            start = time.monotonic()
            while not done.wait(10.0):
                for node, pid in {**node_pids(out), ORCHESTRATOR: os.getpid()}.items():
                    rss = rss_kib(pid)
                    if rss is not None:
                        samples[node].append((time.monotonic() - start, rss))

        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
        scenario = load_scenario("stride_nominal", {"exo_trajectory": {"duration": args.duration}})
        document = run_graph(RunRequest(scenario, "pd_adrc", mode="realtime", out=out,
                                        bag=out / "bag", realtime_priority=args.rt_priority))
        done.set()
        watcher.join()
        bag_size = sum(p.stat().st_size for p in (out / "bag").glob("*"))
    t = document["timing"]
    priority = t["realtime_priority"]
    print(f"realtime soak, {args.duration:g} s of stride_nominal with recording, "
          + (f"SCHED_FIFO {priority}" if priority else "normal scheduling"))
    lateness = t["tick_lateness_ms"]
    print(f"tick schedule: {t['achieved_rate_hz']:.3f} Hz overall, first tenth "
          f"{t['rate_first_tenth_hz']:.3f} Hz, last tenth {t['rate_last_tenth_hz']:.3f} Hz; "
          f"last sample {t['sample_clock_lag_s'] * 1e3:.3f} ms after its due time; "
          f"lateness p50/p99/max {lateness['p50']:.3f}/{lateness['p99']:.3f}/"
          f"{lateness['max']:.3f} ms; {t['catch_up_ticks']} samples caught up; "
          f"gap p99 {t['tick_gap_ms']['p99']:.3f} ms, max {t['tick_gap_ms']['max']:.3f} ms; "
          f"{t['late_ticks']} wake-ups over 1.5 ms apart; {t['commands_missed_tick']} commands "
          f"missed their tick; {t['watchdog_ticks']} watchdog ticks")
    print(f"samples: {document['samples']}, metrics lost {document['lost_samples']}; bag "
          f"{document['bag_samples']['/joint_states']} /joint_states, complete "
          f"{document['bag_complete']}, {bag_size / 1e6:.1f} MB")
    for node, series in samples.items():
        growth = rss_growth(series, args.warmup)
        if growth is not None:
            print(f"{node}: RSS {growth[0] / 1024:.1f} MiB after {args.warmup:g} s -> "
                  f"{growth[1] / 1024:.1f} MiB at the end, peak "
                  f"{max(rss for _, rss in series) / 1024:.1f} MiB")
    expected = round(args.duration / scenario.plant.dt)
    results = checks(document, expected, samples, args.warmup)
    for passed, line in results:
        print(f"{'pass' if passed else 'FAIL'}: {line}")
    failed = [line for passed, line in results if not passed]
    for line in failed:
        print(f"soak: failed: {line}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
