"""A scenario's leg as a URDF: the plant's model (a patient's, when a parameter file gives
one), the controller's range-of-motion table and torque limit (exo_plant.urdf)."""
from __future__ import annotations

from exo_plant.urdf import robot_description
from exo_trajectory.params import limits_from_params

from .scenario import Scenario


def scenario_robot_description(scenario: Scenario) -> str:
    """The URDF of ``scenario``'s leg: what /robot_description carries and ``exo urdf``
    prints."""
    controller = scenario.parameters["exo_controller"]
    limits, _enforce = limits_from_params(controller)
    sources = ", ".join(path.name for path in scenario.files)
    return robot_description(scenario.plant.model.params, limits,
                             tuple(controller["torque_limit"]),
                             comment=f"Scenario {scenario.name}: {sources}.")
