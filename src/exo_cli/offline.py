"""``exo offline``: a scenario's closed loop at its dt, without ROS (exo_sim.offline)."""
from __future__ import annotations

import sys
from pathlib import Path

from exo_common.errors import Diverged
from exo_controller.adrc import CONTROLLER_TYPES
from exo_sim.offline import run_offline
from exo_sim.results import metrics_table, write_metrics_json

from .common import (
    RUN_FAILED,
    add_params_file,
    load,
    output_folder,
    print_events,
    print_progress,
    switch,
)


def register(commands) -> None:
    """Add ``exo offline`` to the subcommands ``commands``."""
    offline = commands.add_parser(
        "offline", help="run a scenario's closed loop without ROS (fast, same numbers)",
        description="Run a scenario's closed loop at its dt without ROS; print the "
                    "indices and write OUT/metrics.json.")
    offline.add_argument("--scenario", required=True, help="scenario name (exo scenarios)")
    offline.add_argument("--controller", choices=CONTROLLER_TYPES,
                         help="control law at start (default: the scenario's)")
    offline.add_argument("--duration", type=float, metavar="T",
                         help="seconds to simulate (default: the scenario's)")
    offline.add_argument("--switch", type=switch, action="append", default=[],
                         metavar="T=C", help="switch to controller C at time T (repeatable)")
    add_params_file(offline)
    offline.add_argument("--out", type=Path, metavar="DIR",
                         help="output directory (default: results/offline/SCENARIO_CONTROLLER)")
    offline.set_defaults(handler=run)


def run(args) -> int:
    """``exo offline``: run the loop (with progress on a terminal), print, write."""
    scenario = load(args)
    law = args.controller or scenario.controller.controller_type
    out = output_folder(args.out or Path("results") / "offline" / f"{scenario.name}_{law}")
    try:
        result = run_offline(scenario, args.controller, None, tuple(args.switch),
                             progress=print_progress if sys.stderr.isatty() else None)
    except Diverged as err:
        print(f"exo: error: the closed loop diverged: {err}", file=sys.stderr)
        return RUN_FAILED
    if sys.stderr.isatty():
        print(file=sys.stderr)
    document = result.as_json("offline")
    path = write_metrics_json(out, document)
    print(f"{scenario.name}  {result.controller}  offline  {result.duration:.3f} s  "
          f"{result.samples} samples  ({result.wall_time:.3f} s wall)")
    print_events(document)
    print(metrics_table(result.joints))
    print(f"wrote {path}")
    return 0
