"""The controller's safety monitor: leaving the range of motion latches a fault.

When limits are enforced and a measured joint angle leaves [position_min,
position_max] or a speed exceeds velocity_max, the monitor latches: from that
sample on the controller commands zero torque for the rest of the run (a new run,
a new monitor, starts clear: clearing a fault is a decision for the person at the
leg, not for software). The first violation is kept for the report.

A /joint_states sample without velocities (a driver that publishes positions only) has
its speed estimated by :class:`PositionDifference`, so that the speed limit still holds.
"""
from __future__ import annotations

import math

from exo_common.stamps import JOINTS
from exo_trajectory.limits import JointLimits

# rad rms: the realistic leg's encoder noise (config/scenarios/clinical_realistic.yaml,
# docs/realistic_leg.md), the noise a position-only driver's difference must ride out
ENCODER_NOISE = 0.00033
# the estimate's noise at most this share of the smaller speed limit
SPEED_NOISE_SHARE = 0.01


def speed_window(dt: float, velocity_max, noise: float = ENCODER_NOISE) -> int:
    """Samples N of the difference (q(k) - q(k-N)) / (N dt) whose noise, sqrt(2) noise /
    (N dt) rms, is at most SPEED_NOISE_SHARE of the smaller speed limit. At 1 kHz with
    0.33 mrad and the [6, 8] rad/s limits: N = 8, 0.058 rad/s rms (a 1 ms difference
    would have 0.47), the estimate 4 ms behind the leg."""
    return max(1, math.ceil(math.sqrt(2.0) * noise / (SPEED_NOISE_SHARE * min(velocity_max)
                                                     * dt)))


class PositionDifference:
    """Joint speeds from measured positions: the difference over the last ``window``
    samples held (fewer at the start, none at the first: speed 0, positions checked only),
    by the samples' own indices, so a lost sample lengthens the period instead of faking
    a speed. A sample no newer than the last one gives the last estimate again."""

    def __init__(self, window: int, dt: float):
        self.window, self.dt = window, dt
        size = window + 1
        self._index, self._q1, self._q2 = [0] * size, [0.0] * size, [0.0] * size
        self._held = 0  # samples held, up to size
        self._newest = -1  # the slot of the newest sample
        self.estimate = (0.0, 0.0)
        self.estimated = 0  # samples whose speed was estimated

    def speeds(self, index: int, q1: float, q2: float) -> tuple[float, float]:
        size = self.window + 1
        if self._held and index <= self._index[self._newest]:
            return self.estimate
        slot = (self._newest + 1) % size
        self._index[slot], self._q1[slot], self._q2[slot] = index, q1, q2
        self._newest = slot
        self._held = min(self._held + 1, size)
        self.estimated += 1
        if self._held > 1:
            oldest = (slot - self._held + 1) % size
            period = (index - self._index[oldest]) * self.dt
            self.estimate = ((q1 - self._q1[oldest]) / period, (q2 - self._q2[oldest]) / period)
        return self.estimate


class SafetyMonitor:
    def __init__(self, limits: JointLimits, enforce: bool):
        self.limits = limits
        self.enforce = enforce
        self.fault: str | None = None
        self.fault_time: float | None = None

    def violated(self, q1, q2, dq1, dq2):
        """Whether the sample leaves a limit (floats), or which legs' samples do (arrays
        of many legs: a bool array): a position outside [position_min, position_max] or a
        speed above velocity_max, at either joint."""
        lim = self.limits
        (lo1, lo2), (hi1, hi2), (v1, v2) = lim.position_min, lim.position_max, lim.velocity_max
        return ((q1 < lo1) | (q1 > hi1) | (abs(dq1) > v1)
                | (q2 < lo2) | (q2 > hi2) | (abs(dq2) > v2))

    def check(self, t: float, q1: float, q2: float, dq1: float, dq2: float) -> bool:
        """True if torque may be applied at this sample (no fault latched)."""
        if self.fault is not None:
            return False
        if not self.enforce or not self.violated(q1, q2, dq1, dq2):
            return True
        lim = self.limits
        for i, (q, dq) in enumerate(((q1, dq1), (q2, dq2))):
            if q < lim.position_min[i] or q > lim.position_max[i]:
                self.fault = (f"{JOINTS[i]} at {q:.4f} rad left its range "
                              f"[{lim.position_min[i]:.4f}, {lim.position_max[i]:.4f}] rad")
            elif abs(dq) > lim.velocity_max[i]:
                self.fault = (f"{JOINTS[i]} at {dq:.3f} rad/s exceeded its speed limit "
                              f"{lim.velocity_max[i]:g} rad/s")
            if self.fault is not None:
                self.fault_time = t
                return False
        return True
