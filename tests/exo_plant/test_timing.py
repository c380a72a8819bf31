"""The realtime schedule and its timing figures (pure core, no ROS)."""
import pytest

from exo_plant.timing import TickSchedule, TimingStats

DT = 0.001


def test_a_sample_is_due_once_its_time_has_come():
    schedule = TickSchedule(start=100.0, dt=DT)
    assert schedule.due(100.0) == 0
    assert schedule.due(100.0 + 0.9 * DT) == 0
    assert schedule.due(100.0 + 1.01 * DT) == 1
    assert schedule.due(100.0 + 250.5 * DT) == 250


def test_a_sample_due_exactly_now_is_due_despite_rounding():
    now = 51_414.545  # hours after boot: (now - (now - dt)) / dt is 0.99999... here
    assert TickSchedule(start=now - DT, dt=DT).due(now) == 1


def test_sample_k_is_due_k_periods_after_the_start():
    schedule = TickSchedule(start=5.0, dt=DT)
    assert schedule.deadline(1000) == pytest.approx(5.0 + 1.0)
    assert schedule.due(schedule.deadline(1000)) == 1000


def test_a_timers_schedule_puts_each_deadline_at_or_before_its_wake_up():
    origin = 10.0
    first_tick = origin + 3.4 * DT  # the first wake-up came 0.4 periods late
    schedule = TickSchedule.for_timer(origin, first_tick, DT)
    assert schedule.due(first_tick) == 1
    # the next wake-ups are on time: each finds exactly one more sample due
    assert [schedule.due(origin + j * DT + 1e-6) for j in (4, 5, 6)] == [2, 3, 4]


def _run(stats, schedule, wake_ups):
    """Tick as the plant does: every due sample at each wake-up."""
    k = 0
    for now in wake_ups:
        while k < schedule.due(now):
            k += 1
            stats.tick(now, schedule.deadline(k), fresh=True)


def test_a_missed_period_is_caught_up_and_reported():
    schedule = TickSchedule(start=0.0, dt=DT)
    stats = TimingStats(100)
    wake_ups = [(k + 0.1) * DT for k in range(1, 101) if k not in (40, 41, 42)]
    _run(stats, schedule, wake_ups)
    summary = stats.summary("realtime", DT)
    assert summary["ticks"] == 100
    assert summary["catch_up_ticks"] == 3  # samples 40, 41 and 42 ran at 43's wake-up
    assert summary["late_ticks"] == 1  # one wake-up came 4 periods after the one before
    assert summary["tick_lateness_ms"]["max"] == pytest.approx(3.1, abs=1e-9)
    assert summary["sample_clock_lag_s"] == pytest.approx(0.1 * DT, abs=1e-12)


def test_on_schedule_the_rate_over_the_first_and_last_tenth_is_the_target():
    schedule = TickSchedule(start=0.0, dt=DT)
    stats = TimingStats(1000)
    _run(stats, schedule, [(k + 0.2) * DT for k in range(1, 1001)])
    summary = stats.summary("realtime", DT)
    assert summary["rate_first_tenth_hz"] == pytest.approx(1000.0, rel=1e-9)
    assert summary["rate_last_tenth_hz"] == pytest.approx(1000.0, rel=1e-9)
    assert summary["catch_up_ticks"] == 0
