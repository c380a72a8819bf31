"""Where the lockstep graph's time goes: py-spy on the plant and the controller.

Starts a lockstep ``exo run`` of paper_nominal, samples both processes with
py-spy (idle time included, so waiting shows as waiting) for ``--seconds``
after a warm-up, and prints the frames that hold the most samples, by their own
time and inclusive. Needs py-spy (in requirements.txt) and ptrace rights (root
here). Usage: python benchmarks/profile_graph.py [--seconds 5] [--top 12]
"""
from __future__ import annotations

import argparse
import collections
import subprocess
import sys
import tempfile
import time
from pathlib import Path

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
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--top", type=int, default=12)
    args = parser.parse_args()
    py_spy = Path(sys.executable).with_name("py-spy")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        run = subprocess.Popen([sys.executable, "-m", "exo_bringup", "run", "--scenario",
                                "paper_nominal", "--duration", str(10 * args.seconds + 10),
                                "--out", str(out / "run")], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
        try:
            pids = {}
            deadline = time.monotonic() + 60
            while len(pids) < len(NODES) and time.monotonic() < deadline:
                for node in NODES:
                    found = subprocess.run(["pgrep", "-f", f"{node}.node.*{out}"],
                                           capture_output=True, text=True).stdout.split()
                    if found:
                        pids[node] = found[0]
                time.sleep(0.2)
            time.sleep(3.0)  # start-up done, the run under way
            spies = [subprocess.Popen([str(py_spy), "record", "-p", pid, "-d",
                                       str(int(args.seconds)), "-r", "250", "-f", "raw",
                                       "--nonblocking", "-o", str(out / f"{node}.txt")],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                     for node, pid in pids.items()]
            for spy in spies:
                spy.wait()
        finally:
            run.terminate()
            run.wait()
        for node in pids:
            total, own, inclusive = read_raw(out / f"{node}.txt")
            print(f"== {node}: {total} samples over {args.seconds:g} s")
            for frame, n in own.most_common(args.top):
                print(f"  own {n / total:6.1%}  {frame}")
            for frame, n in inclusive.most_common(args.top):
                print(f"  all {n / total:6.1%}  {frame}")


if __name__ == "__main__":
    main()
