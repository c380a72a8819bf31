"""Where the work of `exo sweep` and `exo tune` runs (``--engine local|dask``,
``--workers W``, ``--scheduler tcp://HOST:PORT``)."""
from __future__ import annotations

import argparse

from exo_common.errors import UsageError

from .common import positive_count

ENGINES = ("local", "dask")


def scheduler_address(text: str) -> str:
    """An argparse type: a Dask scheduler's tcp://HOST:PORT."""
    from exo_population.engines import parse_scheduler_address

    try:
        return parse_scheduler_address(text)
    except UsageError as err:
        raise argparse.ArgumentTypeError(str(err).removeprefix(f"--scheduler {text!r}: ")) \
            from None


def add_engine_options(command: argparse.ArgumentParser, work: str, workers: str) -> None:
    """--engine, --workers and --scheduler on ``command``; ``work`` says what runs (e.g.
    "the chunks"), ``workers`` the default number of LocalCluster workers."""
    command.add_argument("--engine", choices=ENGINES,
                         help=f"local: {work} one after the other in this process "
                              "(default); dask: on Dask distributed (a LocalCluster of "
                              "--workers processes, or the cluster of --scheduler)")
    command.add_argument("--workers", type=positive_count, metavar="W",
                         help="worker processes of the LocalCluster (--engine dask; "
                              f"default: {workers})")
    command.add_argument("--scheduler", type=scheduler_address, metavar="tcp://HOST:PORT",
                         help="the scheduler of a running Dask cluster (implies --engine "
                              "dask)")


def chosen_engine(args) -> str:
    """``local`` or ``dask``, from --engine (default: dask with --scheduler, else local);
    refuses --workers and --scheduler where they cannot apply, in one line."""
    engine = args.engine or ("dask" if args.scheduler else "local")
    if engine == "local":
        if args.workers is not None:
            raise UsageError("--workers: only with --engine dask")
        if args.scheduler is not None:
            raise UsageError("--scheduler: only with --engine dask (it implies it)")
    elif args.scheduler is not None and args.workers is not None:
        raise UsageError("--workers: not with --scheduler (the cluster has its workers)")
    return engine
