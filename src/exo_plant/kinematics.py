"""Where the leg is: its joints' positions and its frames, from the joint angles.

Conventions (the model's, exo_plant.model, and the URDF's, exo_plant.urdf):

- The base frame ``pelvis`` follows REP 103: x forward, y left, z up, origin at the hip
  joint's centre.
- q = 0 is the leg hanging straight down (along -z). Both joints turn about -y, so a
  positive hip angle is flexion (the foot swings forward, +x) and a negative knee angle
  is flexion (the shank folds back), as the reference and the range-of-motion table say.
- Frames: ``thigh`` (origin at the hip, turned by q1), ``shank`` (origin at the knee, L1
  down the thigh, turned by q2) and ``foot`` (L2 down the shank, fixed). Each link's
  centre of mass lies on its frame's -z axis (r1, r2 from its joint).

In the sagittal (x, z) plane, with the hip at the origin:

    knee = L1 (sin q1, -cos q1)
    foot = knee + L2 (sin(q1 + q2), -cos(q1 + q2))
"""
from __future__ import annotations

import math
from typing import NamedTuple

from exo_common.cdr import encode_tf_message
from exo_common.ops import SCALAR

BASE_FRAME = "pelvis"
THIGH, SHANK, FOOT = "thigh", "shank", "foot"  # the links' frames, as /tf and the URDF name them
JOINT_AXIS = (0.0, -1.0, 0.0)  # both joints, in their parent's frame


class Transform(NamedTuple):
    """A child frame in its parent's: translation (x, y, z) in m and rotation as a
    unit quaternion (x, y, z, w), as geometry_msgs/TransformStamped carries them."""

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]


def leg_points(L1, L2, q1, q2, ops=SCALAR):
    """(knee_x, knee_z, foot_x, foot_z) in the pelvis frame's x-z plane, in m; floats, or
    arrays (one element per sample or leg) with ``ops`` ARRAY."""
    knee_x = L1 * ops.sin(q1)
    knee_z = -L1 * ops.cos(q1)
    return (knee_x, knee_z,
            knee_x + L2 * ops.sin(q1 + q2), knee_z - L2 * ops.cos(q1 + q2))


def _about_joint_axis(angle: float) -> tuple[float, float, float, float]:
    half = 0.5 * angle
    return (0.0, -math.sin(half), 0.0, math.cos(half))


_IDENTITY = (0.0, 0.0, 0.0, 1.0)


def frame_transforms(L1: float, L2: float, q1: float, q2: float) -> tuple[Transform, ...]:
    """pelvis -> thigh (at the hip), thigh -> shank (at the knee), shank -> foot: the
    transforms /tf carries for joint angles (q1, q2)."""
    return (Transform(BASE_FRAME, THIGH, (0.0, 0.0, 0.0), _about_joint_axis(q1)),
            Transform(THIGH, SHANK, (0.0, 0.0, -L1), _about_joint_axis(q2)),
            Transform(SHANK, FOOT, (0.0, 0.0, -L2), _IDENTITY))


def tf_message(L1: float, L2: float, stamp_ns: int, q1: float, q2: float) -> bytes:
    """The /tf message (tf2_msgs/msg/TFMessage CDR) of joint angles (q1, q2) at sample time
    ``stamp_ns``: what the recorder writes and the live view serves for each sample."""
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return encode_tf_message(sec, nanosec, frame_transforms(L1, L2, q1, q2))
