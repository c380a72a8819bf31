"""Timing of a realtime run: the tick schedule, and figures of latency and misses.

Storage is allocated once for the whole run, so recording a tick or a command
costs an index store, not an allocation.
"""
from __future__ import annotations

import math
from array import array


def percentiles(values: list[float]) -> dict[str, float | None]:
    """p50, p99 and max of ``values`` (nearest rank; None for each when there are none)."""
    if not values:
        return {"p50": None, "p99": None, "max": None}
    ordered = sorted(values)

    def at(q: float) -> float:
        return ordered[min(len(ordered) - 1, int(math.ceil(q * len(ordered))) - 1)]

    return {"p50": at(0.50), "p99": at(0.99), "max": ordered[-1]}


class TickSchedule:
    """Sample k is due at ``start + k * dt`` on the monotonic clock, whatever happened before.

    A timer that skips the periods it missed (rcl's does) lets sample time fall behind
    wall time for good; a plant that asks :meth:`due` on each wake-up and integrates every
    sample that is due catches up instead, so the schedule cannot drift.
    """

    def __init__(self, start: float, dt: float):
        self.start = start
        self.dt = dt

    @classmethod
    def for_timer(cls, origin: float, first_tick: float, dt: float) -> "TickSchedule":
        """The schedule of a timer that fires at ``origin + j dt`` and first ran at
        ``first_tick``: sample 1 is due at the timer's last period before that tick, so
        every later wake-up of the timer comes at or after its sample's due time (a
        schedule started at the first tick itself would put each deadline a moment
        after the wake-up meant for it whenever the first tick was late)."""
        periods = max(1, int((first_tick - origin) / dt))
        return cls(origin + (periods - 1) * dt, dt)

    def due(self, now: float) -> int:
        """The newest sample whose time has come at ``now`` (to a millionth of a period: a
        sample due exactly now, up to rounding of the clock's seconds, is due)."""
        return int((now - self.start) / self.dt + 1e-6)

    def deadline(self, index: int) -> float:
        return self.start + index * self.dt


class TimingStats:
    """Wall-clock events of one run of ``samples`` samples (times in seconds)."""

    def __init__(self, samples: int):
        self.samples = samples
        # flat arrays of doubles: a long realtime run stores its events without growing
        self._published = array("d", [math.nan]) * samples
        self._latency = array("d", [math.nan]) * samples
        self._ticks = array("d", [math.nan]) * samples
        self._lateness = array("d", [math.nan]) * samples
        self.ticks = 0
        self.commands = 0
        self.late_commands = 0
        self.stale_ticks = 0
        self.watchdog_ticks = 0

    def published(self, index: int, now: float) -> None:
        """Sample ``index`` went out at ``now``."""
        if 0 <= index < self.samples:
            self._published[index] = now

    def command(self, index: int, now: float, current: int) -> None:
        """The command for sample ``index`` arrived while ``current`` was the newest sample.

        It missed its tick if a later sample had already been published.
        """
        if not 0 <= index < self.samples:
            return
        self.commands += 1
        if math.isnan(self._latency[index]):
            self._latency[index] = now - self._published[index]
        if index < current:
            self.late_commands += 1

    def tick(self, now: float, deadline: float, fresh: bool) -> None:
        """A realtime tick at ``now`` for a sample due at ``deadline``; ``fresh`` if the
        command for the last sample was there."""
        if self.ticks < self.samples:
            self._ticks[self.ticks] = now
            self._lateness[self.ticks] = now - deadline
        self.ticks += 1
        if not fresh:
            self.stale_ticks += 1

    def summary(self, mode: str, dt: float) -> dict:
        """The "timing" section of metrics.json; durations in milliseconds."""
        published = sum(1 for x in self._published if not math.isnan(x))
        if mode != "realtime":
            return {"mode": mode, "published_samples": published}
        ticks = [t for t in self._ticks if not math.isnan(t)]
        gaps = [(b - a) * 1e3 for a, b in zip(ticks, ticks[1:], strict=False)]
        rate = (len(ticks) - 1) / (ticks[-1] - ticks[0]) if len(ticks) > 1 else None
        tenth = len(ticks) // 10

        def window_rate(part):
            return ((len(part) - 1) / (part[-1] - part[0])
                    if len(part) > 1 and part[-1] > part[0] else None)
        latency = [x * 1e3 for x in self._latency if not math.isnan(x)]
        lateness = [x * 1e3 for x in self._lateness if not math.isnan(x)]
        return {
            "mode": mode,
            "target_rate_hz": 1.0 / dt,
            "achieved_rate_hz": rate,
            # drift shows as different rates over the first and the last tenth of the run
            "rate_first_tenth_hz": window_rate(ticks[:tenth]),
            "rate_last_tenth_hz": window_rate(ticks[-tenth:]) if tenth else None,
            # how far the last sample ran behind its due time (it does not add up over a run)
            "sample_clock_lag_s": lateness[-1] / 1e3 if lateness else None,
            "ticks": self.ticks,
            # between the ticks of consecutive samples (0 within a catch-up)
            "tick_gap_ms": percentiles(gaps),
            # wake-ups more than 1.5 periods after the one before
            "late_ticks": sum(1 for g in gaps if g > 1.5 * dt * 1e3),
            # time from a sample's due time to its tick
            "tick_lateness_ms": percentiles(lateness),
            # samples integrated more than a period after their due time, in a catch-up
            "catch_up_ticks": sum(1 for x in lateness if x > dt * 1e3),
            "latency_ms": percentiles(latency),
            # samples of the run published (each once; the resends of lockstep not counted)
            "published_samples": published,
            "commands": self.commands,
            "commands_missed_tick": self.late_commands,
            "samples_without_command": sum(
                1 for x in self._latency[:max(0, self.ticks)] if math.isnan(x)),
            "stale_command_ticks": self.stale_ticks,
            "watchdog_ticks": self.watchdog_ticks,
        }
