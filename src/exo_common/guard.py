"""Incoming JointState messages, and Float64MultiArray effort commands, checked before
anything acts on them.

Every refused message is counted by its reason and never applied. JointState joints are
matched by name: ``[knee, hip]`` is reordered, anything else is refused. An effort
command's data is in joint order (ros2_controllers' JointGroupEffortController has no
names either): one value per joint, all finite.
"""
from __future__ import annotations

import math

from .cdr import CdrError, decode_effort_command, decode_joint_state
from .stamps import JOINTS, sample_index

_JOINTS_IN_ORDER = list(JOINTS)
_JOINTS_SORTED = sorted(JOINTS)
_SIZES = (0, len(JOINTS))  # each array is empty or has one value per joint
REASONS = ("malformed", "unknown_joints", "wrong_size", "non_finite", "stamp_backwards",
           "stamp_ahead")
# an effort command names no joints; a lockstep plant refuses one without a stamp
EFFORT_REASONS = ("malformed", "wrong_size", "non_finite", "stamp_missing", "stamp_backwards",
                  "stamp_ahead")


class _Counted:
    """Counts of accepted and refused messages, by reason."""

    REASONS: tuple[str, ...] = ()

    def __init__(self, dt_ns: int):
        self.dt_ns = dt_ns
        self.refused = dict.fromkeys(self.REASONS, 0)
        self.accepted = 0

    @property
    def refused_total(self) -> int:
        return sum(self.refused.values())

    def refuse(self, reason: str):
        """Count a message :meth:`read` accepted as refused for ``reason`` after all
        (stamp rules are each node's own)."""
        self.accepted -= 1
        return self._refuse(reason)

    def _refuse(self, reason: str):
        self.refused[reason] += 1
        return None


class MessageGuard(_Counted):
    """Reads JointState bytes into (sample index, position, velocity, effort) or refuses."""

    REASONS = REASONS

    def __init__(self, dt_ns: int, need_position: bool, need_effort: bool):
        super().__init__(dt_ns)
        self.need_position = need_position
        self.need_effort = need_effort

    def read(self, data: bytes):
        """(index, position, velocity, effort) in [hip, knee] order, or None (counted).

        The node then applies its own rule on stamps and calls :meth:`refuse` for
        a message it refuses on that account.
        """
        try:
            sec, nanosec, names, position, velocity, effort = decode_joint_state(data)
        except CdrError:
            return self._refuse("malformed")
        in_order = names == _JOINTS_IN_ORDER
        if not in_order and sorted(names) != _JOINTS_SORTED:
            return self._refuse("unknown_joints")
        # sensor_msgs/JointState's rule for each array, the names being the two joints
        if len(position) not in _SIZES or len(velocity) not in _SIZES or \
                len(effort) not in _SIZES or (self.need_position and not position) or \
                (self.need_effort and not effort):
            return self._refuse("wrong_size")
        if not in_order:
            order = [names.index(joint) for joint in JOINTS]
            position, velocity, effort = (tuple(a[i] for i in order) if a else a
                                          for a in (position, velocity, effort))
        if not math.isfinite(sum(position) + sum(velocity) + sum(effort)):
            return self._refuse("non_finite")
        self.accepted += 1
        return sample_index(sec, nanosec, self.dt_ns), position, velocity, effort


class EffortCommandGuard(_Counted):
    """Reads Float64MultiArray effort commands into (sample index or None, (), (), effort),
    the shape of :meth:`MessageGuard.read`'s commands, or refuses. The index is None when
    the layout carries no stamp (exo_common.cdr.decode_effort_command): the plant's rules
    say what that means."""

    REASONS = EFFORT_REASONS

    def read(self, data: bytes):
        try:
            stamp, effort = decode_effort_command(data)
        except CdrError:
            return self._refuse("malformed")
        if len(effort) != len(JOINTS):
            return self._refuse("wrong_size")
        if not math.isfinite(sum(effort)):
            return self._refuse("non_finite")
        self.accepted += 1
        index = None if stamp is None else sample_index(0, stamp, self.dt_ns)
        return index, (), (), effort
