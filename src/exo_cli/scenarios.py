"""``exo scenarios`` and ``exo urdf``: the scenarios, and the leg a scenario simulates."""
from __future__ import annotations

from exo_common.data import config_dir
from exo_common.errors import UsageError
from exo_sim.scenario import describe, list_scenarios, load_scenario

from .common import add_params_file


def register(commands) -> None:
    """Add ``exo scenarios`` and ``exo urdf`` to the subcommands ``commands``."""
    scenarios = commands.add_parser("scenarios", help="list the scenarios, one line each")
    scenarios.set_defaults(handler=_scenarios)

    urdf = commands.add_parser(
        "urdf", help="print the URDF of a scenario's leg",
        description="Print the URDF of the leg the scenario simulates (links, joints, "
                    "inertias from the plant parameters; joint limits from the "
                    "range-of-motion table and the torque limit): a --params-file with a "
                    "patient's model gives that patient's leg. /robot_description carries "
                    "the same text during a run.")
    urdf.add_argument("--scenario", default="paper_nominal",
                      help="scenario name (exo scenarios; default: paper_nominal)")
    add_params_file(urdf)
    urdf.set_defaults(handler=_urdf)


def _scenarios(_args) -> int:
    names = list_scenarios()
    if not names:
        raise UsageError(f"no scenarios in {config_dir() / 'scenarios'}")
    width = max(len(n) for n in names)
    for name in names:
        print(f"{name.ljust(width)}  {describe(name)}")
    return 0


def _urdf(args) -> int:
    from exo_sim.robot import scenario_robot_description

    print(scenario_robot_description(load_scenario(args.scenario,
                                                   params_files=tuple(args.params_file))),
          end="")
    return 0
