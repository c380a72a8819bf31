"""Parameters of the plant node: the simulator's plus how a run is paced."""
from exo_common.commands import COMMAND_INTERFACE_SPECS
from exo_common.params import ParamSpec

from .simulator import PLANT_PARAM_SPECS

MODES = ("lockstep", "realtime")

PLANT_NODE_PARAM_SPECS = PLANT_PARAM_SPECS + (
    ParamSpec("mode", "string", "lockstep",
              "lockstep: advance when the command for the current sample arrives; "
              "realtime: tick on a wall-clock timer holding the latest command",
              choices=MODES, read_only=True),
    ParamSpec("duration", "double", 8.0, "samples published: duration / dt, s",
              low=0.0, low_open=True, high=1e6, read_only=True),
    ParamSpec("clock_period", "double", 0.025,
              "period of /clock in sample time, s (40 Hz, as ros2 bag play --clock)",
              low=0.0, low_open=True, high=1.0, read_only=True),
    ParamSpec("command_timeout", "double", 0.02,
              "realtime watchdog: with no fresh command for this long, zero torque (safe "
              "torque off) from the next tick, s", low=0.0, low_open=True, high=10.0),
    ParamSpec("lockstep.resend_period", "double", 0.2,
              "lockstep: publish the waiting sample again after this wall time, s",
              low=0.0, low_open=True, high=10.0),
    ParamSpec("lockstep.hold_at", "double", -1.0,
              "lockstep: stop before publishing the first sample at or after this time, s, "
              "until ~/resume is called (negative: never); how a switch lands on a sample",
              low=-1.0, high=1e6),
    ParamSpec("lockstep.command_timeout", "double", 10.0,
              "lockstep: end the run with an error when no command came for this "
              "wall time, s", low=0.0, low_open=True, high=3600.0),
) + COMMAND_INTERFACE_SPECS
