"""Sample time on the grid k * dt, in integer nanoseconds (exact, no drift)."""
import math

JOINTS = ("hip", "knee")


def dt_to_ns(dt: float) -> int:
    return int(round(dt * 1e9))


def sample_index(sec: int, nanosec: int, dt_ns: int) -> int:
    """Sample index k of the time sec + nanosec on the grid k * dt (nearest)."""
    return (sec * 1_000_000_000 + nanosec + dt_ns // 2) // dt_ns


def first_sample_at(time_s: float, dt: float) -> int:
    """The first sample at or after ``time_s`` (a sample within 1e-9 dt of it counts): where
    a switch acts and a lockstep plant holds, offline and in the graph."""
    return int(math.ceil(time_s / dt - 1e-9))
