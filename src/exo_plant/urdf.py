"""The leg as a URDF, generated from the plant's parameters (a patient's leg gives its own).

Links ``pelvis`` (the fixed base), ``thigh``, ``shank`` and ``foot``; revolute joints
``hip`` and ``knee`` about -y (exo_plant.kinematics states the conventions: q = 0
hanging, hip flexion and knee extension positive), and a fixed ``ankle`` at the shank's
end. Each link's inertial is the model's: mass m_i on the link's axis r_i below its joint,
and I_i about the centre of mass, around an axis parallel to the joint's (iyy; the model's
I1, I2). The inertia about the link's long axis (izz) and ixx are not part of the planar
model: ixx = iyy (a link symmetric about its axis) and izz = iyy / 10, which satisfies the
triangle inequalities and leaves the sagittal dynamics unchanged. Joint limits: position
and velocity from the range-of-motion table
(``limits.*``), effort from the command's torque limit.

The URDF is the ``textbook`` rigid body. The ``paper`` variant (Eq. 3-5 as printed) is not
the dynamics of any rigid body; its URDF is the same leg, and says so in a comment.
"""
from __future__ import annotations

import re
from xml.sax.saxutils import escape

from exo_common.stamps import JOINTS

from .kinematics import BASE_FRAME, FOOT, JOINT_AXIS, SHANK, THIGH
from .model import PlantParams

ROBOT_NAME = "exo_leg"
_AXIAL_FRACTION = 0.1  # izz / iyy, see the module docstring
_RADIUS = {THIGH: 0.06, SHANK: 0.045}  # m, how thick the viewer draws the links


def _number(value: float) -> str:
    # repr is exact: a parser reads back the very float the model uses
    return repr(float(value))


def _xyz(x: float, y: float, z: float) -> str:
    return " ".join(_number(v) for v in (x, y, z))


def _link(name: str, length: float, com: float, mass: float, inertia: float,
          colour: str) -> str:
    return f"""  <link name="{name}">
    <inertial>
      <origin xyz="{_xyz(0, 0, 0.0 - com)}" rpy="0 0 0"/>
      <mass value="{_number(mass)}"/>
      <inertia ixx="{_number(inertia)}" ixy="0" ixz="0" iyy="{_number(inertia)}" iyz="0"
               izz="{_number(inertia * _AXIAL_FRACTION)}"/>
    </inertial>
    <visual>
      <origin xyz="{_xyz(0, 0, 0.0 - length / 2)}" rpy="0 0 0"/>
      <geometry><cylinder radius="{_number(_RADIUS[name])}" length="{_number(length)}"/></geometry>
      <material name="{colour}"/>
    </visual>
  </link>
"""


def _joint(name: str, parent: str, child: str, drop: float, lower: float, upper: float,
           effort: float, velocity: float) -> str:
    return f"""  <joint name="{name}" type="revolute">
    <parent link="{parent}"/>
    <child link="{child}"/>
    <origin xyz="{_xyz(0, 0, 0.0 - drop)}" rpy="0 0 0"/>
    <axis xyz="{_xyz(*JOINT_AXIS)}"/>
    <limit lower="{_number(lower)}" upper="{_number(upper)}" effort="{_number(effort)}"
           velocity="{_number(velocity)}"/>
  </joint>
"""


def robot_description(params: PlantParams, limits, effort_limit: tuple[float, float],
                      comment: str = "") -> str:
    """The URDF of the leg ``params`` with joint limits ``limits``
    (exo_trajectory.limits.JointLimits) and ``effort_limit`` [hip, knee] in N m;
    ``comment`` (where the values came from) goes into its header."""
    p = params
    note = f"model.variant {p.variant}"
    if p.variant != "textbook":
        note += (": Eq. 3-5 as printed are no rigid body; this is the textbook leg with "
                 "the same parameters")
    # "--" may not appear in an XML comment: a file name's dashes are spaced out
    header = re.sub(r"-{2,}", lambda dashes: " ".join(dashes.group()),
                    escape(f"exo-adrc leg, generated from the plant parameters ({note}). "
                           + comment))
    hip, knee = ((limits.position_min[i], limits.position_max[i], effort_limit[i],
                  limits.velocity_max[i]) for i in range(len(JOINTS)))
    return (f"""<?xml version="1.0"?>
<!-- {header} -->
<robot name="{ROBOT_NAME}">
  <material name="frame"><color rgba="0.25 0.45 0.8 1"/></material>
  <material name="leg"><color rgba="0.85 0.6 0.45 1"/></material>
  <link name="{BASE_FRAME}">
    <visual>
      <geometry><box size="0.12 0.2 0.12"/></geometry>
      <material name="frame"/>
    </visual>
  </link>
"""
            + _link(THIGH, p.L1, p.r1, p.m1, p.I1, "leg")
            + _joint("hip", BASE_FRAME, THIGH, 0.0, *hip)
            + _link(SHANK, p.L2, p.r2, p.m2, p.I2, "leg")
            + _joint("knee", THIGH, SHANK, p.L1, *knee)
            + f"""  <link name="{FOOT}">
    <visual>
      <origin xyz="0.05 0 -0.02" rpy="0 0 0"/>
      <geometry><box size="0.22 0.09 0.05"/></geometry>
      <material name="frame"/>
    </visual>
  </link>
  <joint name="ankle" type="fixed">
    <parent link="{SHANK}"/>
    <child link="{FOOT}"/>
    <origin xyz="{_xyz(0, 0, 0.0 - p.L2)}" rpy="0 0 0"/>
  </joint>
</robot>
""")
