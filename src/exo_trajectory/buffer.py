"""Reference samples received ahead of time, looked up by sample index.

The trajectory node sends the reference in chunks; the controller and the
metrics node keep them here and ask for the sample at index k (t = k dt).
Time is an integer count of samples, so lookups are exact.
"""
from __future__ import annotations

import math

import numpy as np

from exo_common.cdr import CdrError, decode_joint_trajectory, decode_trajectory_head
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
        if index - self._lowest > len(samples):
            # a jump wider than what is held (a far stamp): one pass over the samples,
            # never one step per index skipped
            self._samples = {k: v for k, v in samples.items() if k >= index}
        else:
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
        if not all(map(math.isfinite, sample)):  # each value (a sum can overflow)
            raise MalformedReference(f"point {i} has a value that is not finite")
        samples.append(sample)
    return start, samples


# A point of [hip, knee] positions, velocities and accelerations and no effort, as CDR lays
# it out from a payload offset that is 4 mod 8 (where the points of a chunk with an empty
# frame_id and the joints hip and knee begin): every point is then 80 bytes.
_POINT = np.dtype({
    "names": ["n_positions", "positions", "n_velocities", "velocities", "n_accelerations",
              "accelerations", "n_effort", "sec", "nanosec"],
    "formats": ["<u4", ("<f8", 2), "<u4", ("<f8", 2), "<u4", ("<f8", 2), "<u4", "<i4", "<u4"],
    "offsets": [0, 4, 20, 28, 44, 52, 68, 72, 76], "itemsize": 80})


def reference_samples_from_cdr(data: bytes, dt_ns: int) -> tuple[int, list[tuple]]:
    """:func:`reference_samples` of a JointTrajectory's CDR bytes, with the same result and
    the same refusals (MalformedReference; CdrError for bytes that are no JointTrajectory).

    The points of the trajectory node's chunks are read at once as an array (a
    500-point chunk in a tenth of a millisecond); any other layout, and any chunk that
    fails a check, is read point by point, where the check names what is wrong."""
    try:
        header, names, count, offset = decode_trajectory_head(data)
    except CdrError as err:
        raise MalformedReference(f"not a JointTrajectory: {err}") from None
    end = offset + count * _POINT.itemsize
    if names == list(JOINTS) and (offset - 4) % 8 == 4 and end <= len(data):
        points = np.frombuffer(data, _POINT, count, offset)
        time_ns = points["sec"].astype(np.int64) * 1_000_000_000 + points["nanosec"]
        values = np.column_stack([points["positions"][:, 0], points["velocities"][:, 0],
                                  points["accelerations"][:, 0], points["positions"][:, 1],
                                  points["velocities"][:, 1], points["accelerations"][:, 1]])
        if ((points["n_positions"] == 2).all() and (points["n_velocities"] == 2).all()
                and (points["n_accelerations"] == 2).all() and (points["n_effort"] == 0).all()
                and ((time_ns + dt_ns // 2) // dt_ns == np.arange(count)).all()
                and np.isfinite(values).all()):
            stamp = header.stamp
            return sample_index(stamp.sec, stamp.nanosec, dt_ns), list(map(tuple, values.tolist()))
    try:
        return reference_samples(decode_joint_trajectory(data), dt_ns)
    except CdrError as err:
        raise MalformedReference(f"not a JointTrajectory: {err}") from None
