"""Where the lockstep graph's time goes: py-spy on the plant and the controller.

Starts a lockstep ``exo run`` of paper_nominal, samples both processes with
py-spy for ``--seconds`` after a warm-up, and prints the frames that hold the
most samples, by their own time and inclusive. py-spy leaves out threads it sees
as idle (the executor thread waiting), but not the 1 kHz loop blocked in rcl's
wait: that shows as the wait line of ``HotPath.spin``, so waiting for the other
process is visible. Needs py-spy (in requirements.txt) and ptrace rights (root
here). Usage: python -m exo_bench.profile_graph [--seconds 5] [--top 12]
"""
from __future__ import annotations

import argparse
import collections
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .soak import node_pids

NODES = ("exo_plant", "exo_controller")


def read_raw(path: Path) -> tuple[int, collections.Counter, collections.Counter]:
    """(samples, own samples per frame, inclusive samples per frame) of a py-spy raw file."""
    total, own, inclusive = 0, collections.Counter(), collections.Counter()
    for line in path.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        frames, n = stack.split(";"), int(count)
        total += n
        own[frames[-1]] += n
        for frame in set(frames):
            inclusive[frame] += n
    return total, own, inclusive


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, default=5)
    parser.add_argument("--top", type=int, default=12)
    args = parser.parse_args()
    py_spy = Path(sys.executable).with_name("py-spy")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        # long enough in sim time that the run outlasts the sampling at up to 10x real time
        run = subprocess.Popen([sys.executable, "-m", "exo_cli", "run", "--scenario",
                                "paper_nominal", "--duration", str(10 * args.seconds + 10),
                                "--out", str(out / "run")], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
        try:
            pids = {}
            deadline = time.monotonic() + 60
            while len(pids) < len(NODES) and time.monotonic() < deadline:
                pids = {node: pid for node, pid in node_pids(out).items() if node in NODES}
                time.sleep(0.2)
            time.sleep(3.0)  # start-up done, the run under way
            if len(pids) < len(NODES):
                raise SystemExit(f"error: found only {sorted(pids)} of {NODES} running")
            spies = {node: subprocess.Popen([str(py_spy), "record", "-p", str(pid), "-d",
                                             str(args.seconds), "-r", "250", "-f", "raw",
                                             "--nonblocking",
                                             "-o", str(out / f"{node}.txt")],
                                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                            text=True)
                     for node, pid in pids.items()}
            for node, spy in spies.items():
                _, err = spy.communicate()
                if spy.returncode != 0 or not (out / f"{node}.txt").exists():
                    raise SystemExit(f"error: py-spy on {node} failed (status "
                                     f"{spy.returncode}): {err.strip()[-300:]}")
        finally:
            run.terminate()
            run.wait()
        for node in pids:
            total, own, inclusive = read_raw(out / f"{node}.txt")
            if not total:
                print(f"== {node}: no samples")
                continue
            print(f"== {node}: {total} samples over {args.seconds:g} s")
            for frame, n in own.most_common(args.top):
                print(f"  own {n / total:6.1%}  {frame}")
            for frame, n in inclusive.most_common(args.top):
                print(f"  all {n / total:6.1%}  {frame}")


if __name__ == "__main__":
    main()
