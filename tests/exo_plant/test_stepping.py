"""The plant's stepping rules, lockstep and realtime, one test per rule, without ROS.

Times are made up and passed in: nothing here waits or reads a clock."""
import pytest

from exo_plant import stepping
from exo_plant.actuator import ActuatorParams
from exo_plant.model import ExoskeletonModel, PlantParams
from exo_plant.simulator import PlantSimulator
from exo_plant.stepping import LockstepRules, RealtimeRules
from exo_plant.timing import TimingStats
from exo_plant.watchdog import CommandWatchdog

DT = 0.001
START = ((0.3, -0.2), (0.0, 0.0))
TORQUE = (3.0, -1.0)
RESEND, TIMEOUT = 0.2, 10.0  # lockstep.resend_period, lockstep.command_timeout
ORIGIN = 100.0  # the realtime timer's creation, s on the monotonic clock
WATCHDOG_TIMEOUT = 0.0035  # s: a command counts for 3 periods and a half


def _sim(**options):
    sim = PlantSimulator(ExoskeletonModel(PlantParams(variant="textbook")), DT, **options)
    sim.reset(*START)
    return sim


def _lockstep(samples=10, hold_index=-1, **options):
    rules = LockstepRules(_sim(**options), samples)
    rules.hold_index = hold_index
    rules.start(0.0)
    return rules


def _advanced(steps):
    """(q, q') of a simulator of its own after ``steps`` periods with TORQUE held."""
    sim = _sim()
    for _ in range(steps):
        sim.step(*TORQUE)
    return sim.q1, sim.q2, sim.dq1, sim.dq2


# -- lockstep --------------------------------------------------------------
def test_the_command_for_the_waiting_sample_advances_and_publishes_the_next():
    rules = _lockstep()
    assert rules.command(0, TORQUE, 1.0) == stepping.PUBLISH
    sim = rules.sim
    assert sim.k == 1 and rules.awaiting == 1 and rules.applied == TORQUE
    assert (sim.q1, sim.q2, sim.dq1, sim.dq2) == _advanced(1)


def test_the_applied_torque_is_the_actuators_output():
    rules = _lockstep(actuator=ActuatorParams(torque_limit=(2.0, 2.0), command_delay=1))
    rules.command(0, TORQUE, 1.0)
    assert rules.applied == (0.0, 0.0)  # the command for sample 0 acts from sample 1
    rules.command(1, (0.5, 0.5), 1.0)
    assert rules.applied == (2.0, -1.0) == rules.sim.applied  # limited to 2 N m


def test_a_command_before_the_start_is_ignored():
    rules = LockstepRules(_sim(), 10)
    assert rules.command(0, TORQUE, 0.0) == stepping.IGNORED
    assert rules.sim.k == 0


def test_a_command_for_a_sample_not_published_yet_is_ahead():
    rules = _lockstep()
    assert rules.command(1, TORQUE, 0.0) == stepping.AHEAD
    assert rules.sim.k == 0 and rules.applied == (0.0, 0.0)


def test_an_answer_to_the_sample_before_is_ignored_and_an_older_one_refused():
    rules = _lockstep()
    for k in range(3):
        rules.command(k, TORQUE, 0.0)
    # the controller answering sample 2 again after a resend of it came too late to matter
    assert rules.command(2, (9.0, 9.0), 0.0) == stepping.IGNORED
    assert rules.command(1, (9.0, 9.0), 0.0) == stepping.BACKWARDS
    assert rules.sim.k == 3 and rules.applied == TORQUE


def test_the_last_sample_ends_the_run():
    rules = _lockstep(samples=3)
    assert [rules.command(k, TORQUE, 0.0) for k in range(3)] == [
        stepping.PUBLISH, stepping.PUBLISH, stepping.FINISHED]
    assert rules.finished and not rules.running and rules.sim.k == 2  # nothing integrated after
    assert rules.command(3, TORQUE, 0.0) == stepping.IGNORED
    assert rules.watch(100.0, RESEND, TIMEOUT) == stepping.IGNORED


def test_a_hold_stops_at_its_sample_until_resumed():
    rules = _lockstep(hold_index=2)
    assert rules.command(0, TORQUE, 0.0) == stepping.PUBLISH
    assert rules.command(1, TORQUE, 0.0) == stepping.HOLD
    assert rules.held and rules.sim.k == 2 and rules.hold_index == -1
    assert rules.command(2, TORQUE, 0.0) == stepping.AHEAD  # sample 2 is not out yet
    assert rules.watch(50.0, RESEND, TIMEOUT) == stepping.IGNORED  # holding is not waiting
    assert rules.resume(60.0)
    assert rules.watch(60.1, RESEND, TIMEOUT) == stepping.IGNORED  # waiting from the resume
    assert rules.command(2, TORQUE, 60.2) == stepping.PUBLISH
    assert (rules.sim.q1, rules.sim.q2, rules.sim.dq1, rules.sim.dq2) == _advanced(3)


def test_resume_refuses_when_not_holding():
    rules = _lockstep()
    assert not rules.resume(1.0)
    assert rules.awaiting == 0


def test_the_waiting_sample_is_resent_every_resend_period():
    rules = _lockstep()
    verdicts = [rules.watch(now, RESEND, TIMEOUT) for now in (0.1, 0.25, 0.3, 0.44, 0.46)]
    assert verdicts == [stepping.IGNORED, stepping.RESEND, stepping.IGNORED, stepping.IGNORED,
                        stepping.RESEND]


def test_an_advance_restarts_the_wait():
    rules = _lockstep()
    rules.command(0, TORQUE, 5.0)
    assert rules.watch(5.1, RESEND, TIMEOUT) == stepping.IGNORED
    assert rules.watch(5.21, RESEND, TIMEOUT) == stepping.RESEND
    assert rules.watch(14.9, RESEND, TIMEOUT) == stepping.RESEND  # 10 s from 5.0, not from 0


def test_after_command_timeout_without_an_advance_the_plant_gives_up():
    rules = _lockstep()
    for now in (0.3, 5.0, 9.9):  # resends do not restart the timeout
        assert rules.watch(now, RESEND, TIMEOUT) == stepping.RESEND
    assert rules.watch(10.01, RESEND, TIMEOUT) == stepping.GIVE_UP
    assert rules.reason == ("no /joint_command for sample 0 (t = 0.000 s) within "
                            "lockstep.command_timeout = 10 s")
    assert rules.finished and rules.command(0, TORQUE, 10.02) == stepping.IGNORED


# -- realtime ----------------------------------------------------------------
# Every run below first wakes at ORIGIN + 1.2 dt: TickSchedule.for_timer then makes sample k
# due at ORIGIN + k dt. A command counts for WATCHDOG_TIMEOUT = 3.5 periods.
FIRST_TICK = ORIGIN + 0.0012


def _realtime(samples=2000, **options):
    """A realtime run, started at ORIGIN, after its first wake-up (sample 1 integrated)."""
    rules = RealtimeRules(_sim(**options), samples, CommandWatchdog(WATCHDOG_TIMEOUT, DT),
                          TimingStats(samples))
    rules.start(ORIGIN)
    assert _wake(rules, FIRST_TICK) == [stepping.KEPT]
    return rules


def _wake(rules, now):
    """One wake-up at ``now``, as the node makes it: every due sample stepped (to the end of
    the run at most); the torque change of each, in order."""
    changes = []
    for _ in range(rules.due(now)):
        changes.append(rules.step(now))
        if rules.finished:
            break
    return changes


def _state(sim):
    return sim.q1, sim.q2, sim.dq1, sim.dq2


def test_a_wake_up_integrates_the_sample_that_is_due():
    rules = _realtime()
    assert rules.sim.k == 1 and rules.schedule.deadline(1) == pytest.approx(ORIGIN + DT)
    assert rules.due(ORIGIN + 0.0019) == 0  # sample 2 is not due yet
    assert rules.due(ORIGIN + 0.0021) == 1


def test_after_missed_periods_every_due_sample_is_integrated_with_the_newest_command():
    rules = _realtime()
    assert rules.command(1, TORQUE, ORIGIN + 0.0013) == stepping.ACCEPTED
    assert _wake(rules, ORIGIN + 0.0042) == [stepping.KEPT] * 3  # samples 2, 3, 4 at once
    assert rules.sim.k == 4 and rules.applied == TORQUE
    alone = _sim()
    alone.step(0.0, 0.0)  # sample 1 had no command yet
    for _ in range(3):
        alone.step(*TORQUE)
    assert _state(rules.sim) == _state(alone)
    summary = rules.timing.summary("realtime", DT)
    assert summary["ticks"] == 4 and summary["catch_up_ticks"] == 2  # samples 2 and 3 late


def test_the_watchdog_cuts_a_silent_controllers_torque_at_the_first_sample_due_too_late():
    rules = _realtime()
    rules.command(1, TORQUE, ORIGIN + 0.0013)
    changes = [_wake(rules, ORIGIN + k * DT + 0.0002) for k in range(2, 6)]
    # sample 5 is due at 0.005, 3.7 ms after the command: more than the timeout
    assert changes == [[stepping.KEPT], [stepping.KEPT], [stepping.KEPT],
                       [stepping.OFF_SILENT]]
    assert rules.applied == (0.0, 0.0) and rules.timing.watchdog_ticks == 1
    assert rules.describe(stepping.OFF_SILENT) == (
        "safe torque off at sample 5 (t = 0.004 s): no /joint_command for 0.004 s; "
        "command_timeout = 0.0035 s")


def test_the_watchdogs_cut_is_zero_torque_at_once_whatever_the_actuator_held():
    """A safe torque off cuts the drive: no delayed command and no lag's tail acts after it."""
    rules = _realtime(actuator=ActuatorParams(bandwidth=(20.0, 20.0), command_delay=2))
    rules.command(1, TORQUE, ORIGIN + 0.0013)
    changes = [_wake(rules, ORIGIN + k * DT + 0.0002) for k in range(2, 6)]
    assert changes[-1] == [stepping.OFF_SILENT]
    assert rules.applied == (0.0, 0.0)


def test_a_catch_up_gives_each_sample_the_torque_it_would_have_had_on_time():
    on_time, late = _realtime(), _realtime()
    for rules in (on_time, late):
        rules.command(1, TORQUE, ORIGIN + 0.0013)
    on_time_changes = [c for k in range(2, 10) for c in _wake(on_time, ORIGIN + k * DT + 2e-4)]
    assert _wake(late, ORIGIN + 0.0092) == on_time_changes == (
        [stepping.KEPT] * 3 + [stepping.OFF_SILENT] + [stepping.KEPT] * 4)
    assert _state(late.sim) == _state(on_time.sim)
    assert late.timing.watchdog_ticks == on_time.timing.watchdog_ticks == 5


def test_the_watchdog_cuts_the_torque_of_a_command_for_a_sample_long_gone():
    rules = _realtime()
    rules.command(1, (1.0, 1.0), ORIGIN + 0.0013)
    _wake(rules, ORIGIN + 0.0032)
    rules.command(2, TORQUE, ORIGIN + 0.0066)  # fresh, but it answers sample 2
    # samples 4..7: sample 7 is due 4 periods after sample 3, which sample 2's command was for
    assert _wake(rules, ORIGIN + 0.0072) == [stepping.KEPT] * 3 + [stepping.OFF_LAGGING]
    assert rules.applied == (0.0, 0.0)
    assert rules.describe(stepping.OFF_LAGGING).endswith(
        "the newest /joint_command answers sample 2; command_timeout = 0.0035 s")


def test_a_fresh_command_releases_the_torque():
    rules = _realtime()
    rules.command(1, TORQUE, ORIGIN + 0.0013)
    _wake(rules, ORIGIN + 0.0092)  # off since sample 5
    assert rules.torque_off and rules.sim.k == 9
    rules.command(9, (2.0, 2.0), ORIGIN + 0.0093)
    assert _wake(rules, ORIGIN + 0.0102) == [stepping.RESTORED]
    assert rules.applied == (2.0, 2.0) and not rules.torque_off
    assert rules.describe(stepping.RESTORED) == \
        "fresh /joint_command at t = 0.009 s: torque restored"


def test_realtime_commands_ahead_or_older_than_the_newest_are_refused():
    rules = _realtime()
    _wake(rules, ORIGIN + 0.0032)
    assert rules.command(4, TORQUE, ORIGIN + 0.0033) == stepping.AHEAD
    assert rules.command(2, TORQUE, ORIGIN + 0.0033) == stepping.ACCEPTED
    assert rules.command(1, (9.0, 9.0), ORIGIN + 0.0034) == stepping.BACKWARDS
    assert rules.command(2, (9.0, 9.0), ORIGIN + 0.0034) == stepping.BACKWARDS  # once only
    assert rules.latest_index == 2 and rules.latest_torque is TORQUE
    assert rules.latest_time == ORIGIN + 0.0033
    assert rules.timing.commands == 3  # the one ahead is not counted


def test_an_unstamped_command_is_refused_in_lockstep_and_moves_nothing():
    rules = _lockstep()
    assert rules.command(None, TORQUE, 1.0) == stepping.UNSTAMPED
    assert rules.sim.k == 0 and rules.awaiting == 0 and rules.applied == (0.0, 0.0)


def test_in_realtime_an_unstamped_command_is_the_newest_on_arrival_under_the_watchdog():
    rules = _realtime()
    _wake(rules, ORIGIN + 0.0022)
    assert rules.command(None, (1.0, 1.0), ORIGIN + 0.0023) == stepping.ACCEPTED
    assert rules.command(None, TORQUE, ORIGIN + 0.0024) == stepping.ACCEPTED  # still k = 2
    assert rules.latest_index == 2 and rules.latest_torque is TORQUE
    changes = [_wake(rules, ORIGIN + k * DT + 0.0002) for k in range(3, 7)]
    assert rules.applied == (0.0, 0.0)  # 3.8 ms after it arrived: cut, as a silent one
    assert changes == [[stepping.KEPT]] * 3 + [[stepping.OFF_SILENT]]


def test_a_realtime_command_before_the_start_is_ignored():
    rules = RealtimeRules(_sim(), 10, CommandWatchdog(WATCHDOG_TIMEOUT, DT), TimingStats(10))
    assert rules.command(0, TORQUE, ORIGIN) == stepping.IGNORED
    assert rules.latest_index == -1


def test_a_plant_more_than_max_lag_behind_its_schedule_ends_the_run():
    rules = _realtime()
    assert rules.due(FIRST_TICK + stepping.MAX_LAG_S) == 1000  # exactly 1 s behind: goes on
    assert not rules.finished
    assert rules.due(FIRST_TICK + stepping.MAX_LAG_S + DT) == stepping.FELL_BEHIND
    assert rules.finished and rules.reason.startswith("the plant fell 1.001 s behind")


def test_the_last_realtime_sample_ends_the_run():
    rules = _realtime(samples=3)
    # sample 2 integrated, then the wake-up due after the last sample (2) integrates nothing
    assert len(_wake(rules, ORIGIN + 0.0052)) == 2
    assert rules.finished and rules.sim.k == 2
    assert rules.command(3, TORQUE, ORIGIN + 0.0053) == stepping.IGNORED
    assert rules.due(ORIGIN + 0.0062) == 0  # a wake-up after the end steps nothing


def test_give_up_and_resend_wait_strictly_longer_than_their_periods():
    """Exactly command_timeout (resend_period) after the wait began is not yet too long."""
    rules = _lockstep()
    rules.command(0, TORQUE, 1.0)  # waiting for sample 1 from 1.0
    assert rules.watch(1.0 + 0.25, 0.25, TIMEOUT) == stepping.IGNORED
    assert rules.watch(1.0 + 0.5, 0.5, 0.5) == stepping.IGNORED  # neither resend nor give up
    assert rules.watch(1.0 + 0.5 + 1e-9, 0.5, 0.5) == stepping.GIVE_UP


def test_a_resumed_plant_is_no_longer_held():
    rules = _lockstep(hold_index=1)
    assert rules.command(0, TORQUE, 0.0) == stepping.HOLD
    assert rules.resume(1.0) and not rules.held
    assert rules.watch(1.0 + RESEND + 0.01, RESEND, TIMEOUT) == stepping.RESEND  # waits again
    assert not rules.resume(2.0)  # a second resume: not holding


def test_a_stopped_run_is_not_running_and_a_held_one_is_released():
    rules = _lockstep(hold_index=1)
    rules.command(0, TORQUE, 0.0)
    rules.stop()
    assert (rules.running, rules.finished, rules.held) == (False, True, False)
    assert rules.watch(100.0, RESEND, TIMEOUT) == stepping.IGNORED


def test_realtime_ticks_without_the_command_for_the_last_sample_are_counted_stale():
    rules = _realtime()  # sample 1 stepped without a command: stale
    rules.command(1, TORQUE, ORIGIN + 0.0013)
    _wake(rules, ORIGIN + 0.0022)  # sample 2, the command for sample 1 there: fresh
    _wake(rules, ORIGIN + 0.0032)  # sample 3, no command for sample 2: stale
    summary = rules.timing.summary("realtime", DT)
    assert (summary["ticks"], summary["stale_command_ticks"]) == (3, 2)


def test_a_stopped_realtime_run_steps_nothing_more():
    rules = _realtime()
    rules.stop()
    assert (rules.running, rules.finished) == (False, True)
    assert rules.due(ORIGIN + 0.01) == 0
    assert rules.command(1, TORQUE, ORIGIN + 0.01) == stepping.IGNORED


def test_new_lockstep_rules_hold_nowhere_and_have_not_run():
    rules = LockstepRules(_sim(), 10)
    assert (rules.running, rules.finished, rules.held, rules.hold_index) == (False, False,
                                                                            False, -1)
    rules.start(0.0)
    assert [rules.command(k, TORQUE, 0.0) for k in range(3)] == [stepping.PUBLISH] * 3


def test_falling_behind_says_by_how_much_and_why_it_may_be():
    rules = _realtime()
    rules.due(FIRST_TICK + stepping.MAX_LAG_S + DT)
    assert rules.reason == ("the plant fell 1.001 s behind its realtime schedule at "
                            "t = 0.001 s (more than 1 s: was the process stopped?)")


def test_a_forward_effort_plants_reasons_name_its_topic():
    rules = LockstepRules(_sim(), 10, topic="/effort_controller/commands")
    rules.start(0.0)
    assert rules.watch(10.01, RESEND, TIMEOUT) == stepping.GIVE_UP
    assert rules.reason.startswith("no /effort_controller/commands for sample 0 (t = 0.000 s)")
