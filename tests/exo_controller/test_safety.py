"""Safety in the cores and the offline engine: limits, the latched fault, refusals."""
import math

import pytest

from exo_common.cdr import JointStateEncoder
from exo_common.guard import MessageGuard
from exo_controller.safety import SafetyMonitor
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
