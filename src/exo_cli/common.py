"""What the commands of exo_cli share: the exit statuses, --params-file, --switch, counts,
the scenario a command runs, the output folder, and what a run prints beside its
indices."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from exo_common.errors import UsageError
from exo_sim.offline import Switch
from exo_sim.scenario import load_scenario

USAGE_ERROR = 2
RUN_FAILED = 1

PARAMS_FILE_HELP = ("a standard ROS 2 parameter file layered last, after the scenario's "
                    "files, as --ros-args --params-file does, and validated as they are "
                    "(repeatable: a later file wins)")


def add_params_file(command: argparse.ArgumentParser, help: str = PARAMS_FILE_HELP) -> None:
    """--params-file FILE (repeatable) on ``command``."""
    command.add_argument("--params-file", type=Path, action="append", default=[],
                         metavar="FILE", help=help)


def switch(text: str) -> Switch:
    """An argparse type: a --switch T=C."""
    try:
        return Switch.parse(text)
    except UsageError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def positive_count(text: str) -> int:
    """An argparse type: an integer >= 1."""
    try:
        count = int(text)
    except ValueError:
        count = 0
    if count < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return count


def output_folder(out: Path) -> Path:
    """``out``, made if need be, before a run: a path that cannot be a folder is the user's
    mistake, said before the run rather than after it."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"--out {out}: cannot be used as a folder: "
                         f"{err.strerror or err}") from None
    return out


def load(args):
    """The scenario, with --duration validated as the trajectory's duration parameter."""
    overrides = None
    if getattr(args, "duration", None) is not None:
        overrides = {"exo_trajectory": {"duration": args.duration}}
    return load_scenario(args.scenario, overrides, params_files=tuple(args.params_file))


def print_progress(t: float, duration: float) -> None:
    print(f"\r  t = {t:7.2f} / {duration:.2f} s", end="", file=sys.stderr, flush=True)


def print_events(document: dict) -> None:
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
