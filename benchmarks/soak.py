"""Soak test (not in the default suite): realtime mode with recording for a long run.

Samples the resident memory of every node process every 10 s, and reports its
growth from the first sample after a warm-up to the end, with the tick
schedule (achieved rate over the first and last tenth, gap p99, missed and
watchdog ticks) and whether the metrics node and the bag lost samples.
Usage: python benchmarks/soak.py [--duration 600]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import tempfile
import threading
import time
from pathlib import Path

from exo_bringup.cli import parse_rt_priority
from exo_bringup.orchestrator import RunRequest, run_graph
from exo_bringup.scenario import load_scenario

NODES = ("exo_plant", "exo_trajectory", "exo_controller", "exo_metrics")
ORCHESTRATOR = "orchestrator (this process, with the recorder)"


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


def main() -> None:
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
          f"{document['bag_messages']['/joint_states']} /joint_states, complete "
          f"{document['bag_complete']}, {bag_size / 1e6:.1f} MB")
    for node, series in samples.items():
        after = [rss for when, rss in series if when >= args.warmup]
        if len(after) >= 2:
            growth = 100.0 * (after[-1] - after[0]) / after[0]
            print(f"{node}: RSS {after[0] / 1024:.1f} MiB after {args.warmup:g} s -> "
                  f"{after[-1] / 1024:.1f} MiB at the end ({growth:+.2f}%), peak "
                  f"{max(after) / 1024:.1f} MiB")


if __name__ == "__main__":
    main()
