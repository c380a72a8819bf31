"""Check a reference against joint range-of-motion and velocity limits.

Angles follow the model's convention: q = 0 is the leg hanging straight,
hip flexion is positive and knee flexion negative.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from exo_common.params import ParameterError
from exo_common.stamps import JOINTS


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits, [hip, knee]: positions in rad, speeds in rad/s."""

    position_min: tuple[float, float]
    position_max: tuple[float, float]
    velocity_max: tuple[float, float]

    def __post_init__(self):
        for i, joint in enumerate(JOINTS):
            lo, hi, vmax = self.position_min[i], self.position_max[i], self.velocity_max[i]
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ParameterError("limits.position_min", f"{joint}: expected less than "
                                     f"limits.position_max ({hi!r}), got {lo!r}")
            if not (vmax > 0.0 and math.isfinite(vmax)):
                raise ParameterError("limits.velocity_max",
                                     f"{joint}: expected a number > 0, got {vmax!r}")


@dataclass(frozen=True)
class Violation:
    """One limit a profile leaves: where first, where worst, and by how much."""

    joint: str
    limit: str          # "position_min", "position_max" or "velocity_max"
    bound: float        # the limit's value
    first_time: float   # s, first sample outside the limit
    worst_time: float   # s, sample furthest outside
    worst_value: float  # the profile's value there
    excess: float       # how far outside at worst (positive; rad or rad/s)
    duration: float     # s spent outside

    def describe(self) -> str:
        unit = "rad/s" if self.limit == "velocity_max" else "rad"
        deg = "" if unit == "rad/s" else f" ({math.degrees(self.worst_value):.1f} deg)"
        return (f"{self.joint} {self.limit} {self.bound:.4g} {unit} left from "
                f"t={self.first_time:.3f} s for {self.duration:.3f} s; worst "
                f"{self.worst_value:.4g} {unit}{deg} at t={self.worst_time:.3f} s, "
                f"{self.excess:.4g} {unit} beyond")


def check_limits(profile, limits: JointLimits, duration: float, dt: float) -> list[Violation]:
    """Every limit the profile leaves on [0, duration), sampled every dt."""
    return sampled_limit_violations(
        profile.sample_many(np.arange(int(round(duration / dt))) * dt), limits, dt)


def sampled_limit_violations(samples: np.ndarray, limits: JointLimits,
                             dt: float) -> list[Violation]:
    """Every limit left by (N, 6) reference samples taken every dt from t = 0."""
    times = np.arange(len(samples)) * dt
    found = []
    for i, joint in enumerate(JOINTS):
        position, velocity = samples[:, 3 * i], samples[:, 3 * i + 1]
        for name, excess, values, bound in (
                ("position_min", limits.position_min[i] - position, position,
                 limits.position_min[i]),
                ("position_max", position - limits.position_max[i], position,
                 limits.position_max[i]),
                ("velocity_max", np.abs(velocity) - limits.velocity_max[i], velocity,
                 limits.velocity_max[i])):
            outside = np.flatnonzero(excess > 0.0)
            if outside.size:
                worst = int(np.argmax(excess))
                found.append(Violation(joint, name, bound, float(times[outside[0]]),
                                       float(times[worst]), float(values[worst]),
                                       float(excess[worst]), outside.size * dt))
    return found
