"""Parameters of the controller node: the controller's plus what the node publishes."""
from exo_common.commands import COMMAND_INTERFACE_SPECS
from exo_common.params import ParamSpec
from exo_trajectory.params import LIMIT_PARAM_SPECS

from .adrc import CONTROLLER_PARAM_SPECS

CONTROLLER_NODE_PARAM_SPECS = CONTROLLER_PARAM_SPECS + (
    ParamSpec("publish_observer", "bool", False,
              "publish the ESO state on /exo/eso (JointState: position z1, velocity z2, "
              "effort z3 = estimated lumped disturbance f, rad/s^2)", read_only=True),
) + COMMAND_INTERFACE_SPECS + LIMIT_PARAM_SPECS
