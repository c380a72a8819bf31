"""Safety in the cores and the offline engine: limits, the latched fault, refusals."""
import math
import random

import pytest

from exo_common.cdr import JointStateEncoder
from exo_common.guard import MessageGuard
from exo_controller.safety import ENCODER_NOISE, PositionDifference, SafetyMonitor, speed_window
from exo_sim.offline import ProfileRefused, run_offline
from exo_sim.scenario import load_scenario
from exo_trajectory.limits import JointLimits

LIMITS = JointLimits((-0.5, -1.9), (2.0, 0.1), (6.0, 8.0))
PUSHED = {"exo_plant": {"disturbance.type": "step_torque", "disturbance.joint": "knee",
                        "disturbance.start_time": 1.0, "disturbance.magnitude": -80.0}}


def test_the_monitor_latches_on_the_first_violation():
    monitor = SafetyMonitor(LIMITS, enforce=True)
    assert monitor.check(0.0, 0.0, 0.0, 1.0, 1.0)
    assert not monitor.check(0.1, 0.0, 0.2, 0.0, 0.0)           # knee above 0.1 rad
    assert monitor.fault_time == 0.1 and "knee" in monitor.fault
    assert not monitor.check(0.2, 0.0, 0.0, 0.0, 0.0)           # back in range: still latched


def test_the_monitor_checks_speed_and_does_nothing_when_not_enforced():
    assert not SafetyMonitor(LIMITS, True).check(0.0, 0.0, 0.0, -6.5, 0.0)
    assert SafetyMonitor(LIMITS, False).check(0.0, 5.0, 5.0, 50.0, 50.0)


def test_a_fault_in_a_run_cuts_the_torque_from_that_sample_on():
    scenario = load_scenario("clinical_stride", PUSHED)
    short, long = (run_offline(scenario, "pd_adrc", duration=d) for d in (1.1, 3.0))
    assert short.safety_fault == long.safety_fault
    assert 1.0 <= long.safety_fault["time"] < 1.1 and "knee" in long.safety_fault["reason"]
    for joint in ("hip", "knee"):  # no torque at all after the fault
        assert long.joints[joint]["iau"] == pytest.approx(short.joints[joint]["iau"], rel=1e-12)


def test_enforced_limits_refuse_a_profile_that_leaves_them():
    scenario = load_scenario("paper_nominal", {"exo_trajectory": {"limits.enforce": True}})
    with pytest.raises(ProfileRefused, match="knee position_"):
        run_offline(scenario, "pd_adrc")


@pytest.mark.parametrize("law", ["pd_adrc", "sm_adrc"])
def test_the_clinical_scenario_hits_its_torque_limits_without_a_fault(law):
    result = run_offline(load_scenario("clinical_stride"), law)
    assert result.saturated_ticks[0] > 0 and result.safety_fault is None


def _bytes(names=("hip", "knee"), position=(0.1, 0.2), velocity=(), effort=(1.0, 2.0), sec=0,
           nanosec=5_000_000):
    return JointStateEncoder(names).encode(sec, nanosec, position, velocity, effort)


@pytest.mark.parametrize("data, reason", [
    (b"\x00\x01\x00\x00garbage", "malformed"),
    (_bytes(names=("hip", "ankle")), "unknown_joints"),
    (_bytes(effort=(1.0,)), "wrong_size"),
    (_bytes(position=(0.1, math.nan)), "non_finite"),
    (_bytes(effort=(math.inf, 0.0)), "non_finite"),
    (_bytes(velocity=(math.nan, 0.0)), "non_finite"),
])
def test_the_guard_refuses_and_counts(data, reason):
    guard = MessageGuard(1_000_000, need_position=True, need_effort=True)
    assert guard.read(data) is None
    assert guard.refused[reason] == 1 and guard.accepted == 0


def test_the_guard_reorders_joints_by_name():
    guard = MessageGuard(1_000_000, need_position=True, need_effort=True)
    index, position, _, effort = guard.read(_bytes(names=("knee", "hip"), position=(0.2, 0.1),
                                                   effort=(2.0, 1.0)))
    assert (index, position, effort) == (5, (0.1, 0.2), (1.0, 2.0))


@pytest.mark.parametrize("data", [
    _bytes(velocity=(0.1,)),                                               # 1 velocity, 2 names
    _bytes(names=("knee", "hip"), position=(0.1, 0.2, 0.3)),               # 3 positions
    _bytes(names=("hip", "knee"), position=(0.1, 0.2, 0.3)),
])
def test_the_guard_checks_every_array_against_the_names(data):
    guard = MessageGuard(1_000_000, need_position=True, need_effort=True)
    assert guard.read(data) is None and guard.refused["wrong_size"] == 1


def test_the_speed_window_keeps_the_encoders_noise_within_1_percent_of_the_limit():
    """0.33 mrad rms: a 1 ms difference has 0.47 rad/s of noise; 8 samples at 1 kHz bring
    it to 0.058 rad/s, 1 % of the 6 rad/s limit."""
    window = speed_window(0.001, (6.0, 8.0))
    assert window == 8
    assert math.sqrt(2.0) * ENCODER_NOISE / (window * 0.001) <= 0.01 * 6.0
    assert math.sqrt(2.0) * ENCODER_NOISE / ((window - 1) * 0.001) > 0.01 * 6.0


def test_speeds_from_positions_follow_a_ramp_and_ride_out_the_noise():
    rng = random.Random(1)
    speeds = PositionDifference(8, 0.001)
    assert speeds.speeds(0, 0.0, 0.0) == (0.0, 0.0)  # nothing to difference yet
    worst = 0.0
    for k in range(1, 2000):
        v1, v2 = speeds.speeds(k, 2.0 * k * 0.001 + rng.gauss(0.0, ENCODER_NOISE),
                               -7.0 * k * 0.001 + rng.gauss(0.0, ENCODER_NOISE))
        if k >= 8:
            worst = max(worst, abs(v1 - 2.0), abs(v2 + 7.0))
    assert worst < 6 * 0.058  # six standard deviations of the estimate's noise
    assert speeds.estimated == 2000


def test_a_fast_leg_without_velocities_trips_the_speed_limit():
    """A knee at 9 rad/s (limit 8) published without velocities: the estimate trips it."""
    monitor = SafetyMonitor(JointLimits((-1.0, -2.0), (1.0, 1.0), (6.0, 8.0)), True)
    speeds = PositionDifference(8, 0.001)
    tripped = None
    for k in range(50):
        q2 = -0.5 + 9.0 * k * 0.001
        if not monitor.check(k * 0.001, 0.0, q2, *speeds.speeds(k, 0.0, q2)):
            tripped = k
            break
    assert tripped == 1 and "speed" in monitor.fault


def test_a_repeated_or_older_sample_gives_the_last_estimate_again():
    speeds = PositionDifference(4, 0.001)
    speeds.speeds(0, 0.0, 0.0)
    first = speeds.speeds(1, 0.001, 0.002)
    assert speeds.speeds(1, 5.0, 5.0) == first
    assert speeds.speeds(0, 5.0, 5.0) == first
    assert speeds.speeds(3, 0.003, 0.006) == pytest.approx((1.0, 2.0))  # a lost sample
