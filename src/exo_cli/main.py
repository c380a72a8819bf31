"""``exo``: the command line of exo-adrc.

A mistake of the user's (unknown scenario, malformed file, bad option: a
:class:`~exo_common.errors.UsageError`) prints one line ``exo: error: ...`` and exits
with status 2. A run that failed (any other ExoError: the graph, the ROS domain, a
damaged bag, a diverging loop) prints one line and exits with status 1. Anything else
is a bug: it keeps its traceback, status 1.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys

from exo_common.errors import ExoError, UsageError

from . import analysis, bench, offline, run, scenarios, sweep, tune
from .common import RUN_FAILED, USAGE_ERROR

# each adds its subcommands, with their handlers (set_defaults(handler=...)), in the order
# of exo --help
COMMANDS = (offline, run, analysis, scenarios, bench, sweep, tune)


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors in one line like every other error of exo."""

    def error(self, message):
        self.exit(USAGE_ERROR, f"exo: error: {self.prog.removeprefix('exo ')}: {message} "
                               f"(see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="exo", description="Observer-based (ADRC) control of a 2-DOF exoskeleton.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                     parser_class=_Parser)
    for command in COMMANDS:
        command.register(commands)
    return parser


def _interrupt(signum, _frame):
    raise KeyboardInterrupt(signal.Signals(signum).name)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    # SIGTERM stops a run as Ctrl-C does: every child is stopped on the way out
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        return args.handler(args)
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
