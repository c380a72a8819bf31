"""``exo bench``: the speed of the offline engine, the graph and the start-up
(exo_bench.suite)."""
from __future__ import annotations

from pathlib import Path


def register(commands) -> None:
    """Add ``exo bench`` to the subcommands ``commands``."""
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
    bench.set_defaults(handler=run)


def run(args) -> int:
    """``exo bench``: run the suite, print its table."""
    from exo_bench import suite as bench

    return bench.main(args.quick, args.out, args.try_events_executor)
