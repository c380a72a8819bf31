"""Reference samples received ahead of time, looked up by sample index.

The trajectory node sends the reference in chunks; the controller and the
metrics node keep them here and ask for the sample at index k (t = k dt).
Time is an integer count of samples, so lookups are exact.
"""
from __future__ import annotations

import math

from exo_common.errors import ExoError
from exo_common.stamps import JOINTS, sample_index


class ReferenceBuffer:
    """Samples (hip, hip', hip'', knee, knee', knee'') by sample index."""

    def __init__(self):
        self._samples: dict[int, tuple] = {}
        self._lowest = 0  # no sample below this index is kept

    def add(self, start_index: int, samples) -> None:
        """Store consecutive samples starting at ``start_index`` (older ones are dropped)."""
        for offset, sample in enumerate(samples):
            index = start_index + offset
            if index >= self._lowest:
                self._samples[index] = tuple(sample)

    def get(self, index: int):
        """The sample at ``index``, or None if it has not arrived."""
        return self._samples.get(index)

    def discard_before(self, index: int) -> None:
        """Forget samples before ``index`` (they will not be asked for again)."""
        samples = self._samples
        for old in range(self._lowest, index):
            samples.pop(old, None)
        self._lowest = max(self._lowest, index)

    def __len__(self) -> int:
        return len(self._samples)


class MalformedReference(ExoError, ValueError):
    """A /exo/reference message that cannot be read as [hip, knee] samples."""


def reference_samples(msg, dt_ns: int) -> tuple[int, list[tuple]]:
    """(first sample index, [(hip, hip', hip'', knee, knee', knee''), ...]) of a
    trajectory_msgs/JointTrajectory (a message object of rclpy's or of rosbags'); raises
    MalformedReference for other joints, points off the sample grid, wrong sizes or a
    value that is not finite."""
    if list(msg.joint_names) != list(JOINTS):
        raise MalformedReference(f"joint_names {list(msg.joint_names)!r}, expected "
                                 f"{list(JOINTS)}")
    start = sample_index(msg.header.stamp.sec, msg.header.stamp.nanosec, dt_ns)
    samples = []
    for i, point in enumerate(msg.points):
        offset = sample_index(point.time_from_start.sec, point.time_from_start.nanosec, dt_ns)
        if offset != i:
            raise MalformedReference(f"point {i} is at sample offset {offset}; points must be "
                                     "consecutive samples")
        p, v, a = point.positions, point.velocities, point.accelerations
        if not (len(p) == len(v) == len(a) == 2):
            raise MalformedReference(f"point {i} does not have 2 positions, velocities and "
                                     "accelerations")
        sample = (p[0], v[0], a[0], p[1], v[1], a[1])
        if not math.isfinite(sum(sample)):
            raise MalformedReference(f"point {i} has a value that is not finite")
        samples.append(sample)
    return start, samples
