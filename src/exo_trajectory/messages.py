"""/exo/reference messages: samples to JointTrajectory and back.

A message holds consecutive samples k0, k0 + 1, ...: header.stamp is k0 dt and
point i has time_from_start i dt. Readers index points by their own time, so
the conversion is exact on the sample grid.
"""
from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from exo_common.ros import set_stamp
from exo_common.stamps import JOINTS

from .buffer import MalformedReference, reference_samples_from_cdr

JOINT_NAMES = list(JOINTS)


def reference_message(profile, start: int, count: int, dt: float, dt_ns: int) -> JointTrajectory:
    """A JointTrajectory of ``count`` samples of ``profile`` from sample index ``start``."""
    samples = profile.sample_many((start + np.arange(count)) * dt)
    msg = JointTrajectory()
    msg.joint_names = JOINT_NAMES
    set_stamp(msg.header.stamp, start, dt_ns)
    points = []
    for i, row in enumerate(samples.tolist()):
        sec, nanosec = divmod(i * dt_ns, 1_000_000_000)
        points.append(JointTrajectoryPoint(
            positions=[row[0], row[3]], velocities=[row[1], row[4]],
            accelerations=[row[2], row[5]], time_from_start=Duration(sec=sec, nanosec=nanosec)))
    msg.points = points
    return msg


class ReferenceReader:
    """Reads /exo/reference messages for a node: refuses (counts and logs) a malformed or
    non-finite one, so no node acts on it."""

    def __init__(self, dt_ns: int, logger):
        self.dt_ns = dt_ns
        self.logger = logger
        self.refused = 0

    def read(self, data: bytes) -> tuple[int, list[tuple]] | None:
        """(first sample index, samples) of a serialized message (a raw subscription's),
        or None if refused."""
        try:
            start, samples = reference_samples_from_cdr(data, self.dt_ns)
        except MalformedReference as err:
            self.refused += 1
            self.logger.warning(f"ignored /exo/reference message: {err}",
                                throttle_duration_sec=1.0)
            return None
        return start, samples
