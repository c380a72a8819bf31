"""The controller's answer rules, one test per rule, without ROS."""
import math
from dataclasses import replace

import pytest

from exo_controller import answer
from exo_controller.adrc import BUMPLESS_STEP, AdrcController, AdrcGains
from exo_controller.answer import AnswerRules
from exo_controller.errors import NonFiniteInputError
from exo_controller.safety import SafetyMonitor
from exo_trajectory.limits import JointLimits

DT = 0.001
# explicit gains, so the golden values below do not follow a change of the defaults
GAINS = AdrcGains(b0_mode="scalar", b0=(1.0, 1.0), eso_bandwidth=(98.0, 98.0),
                  eso_discretization="zoh", kp=(600.0, 600.0), kd=(49.0, 49.0),
                  sm_K=(20.0, 100.0), sm_c=(0.1, 0.01), sm_switching="sign",
                  torque_limit=(500.0, 500.0))
LIMITS = JointLimits((-0.5, -1.9), (2.0, 0.1), (6.0, 8.0))
REF = (0.5, 0.2, -1.0, -0.3, 0.1, 2.0)  # (hip, hip', hip'', knee, knee', knee'')
Q = (0.4, -0.1)
ZERO = (0.0, 0.0)
# the first sample starts the observers at q with zero speed and disturbance estimates:
# PD u = kp (yd - q) + kd yd' (b0 = 1)
PD_FIRST = (600.0 * 0.1 + 49.0 * 0.2, 600.0 * -0.2 + 49.0 * 0.1)  # (69.8, -115.1)
# SM u = (|yd''| + K + c |e'|) sign(e' + c e), e = yd - q, e' = yd'
SM_FIRST = (1.0 + 20.0 + 0.1 * 0.2, 2.0 + 100.0 + 0.01 * 0.1)  # (21.02, 102.001)


def _rules(law="pd_adrc", enforce=False):
    return AnswerRules(AdrcController(GAINS, law, dt=DT), SafetyMonitor(LIMITS, enforce), DT)


def _answer(rules, index, q=Q, reference=REF, applied=None, velocity=ZERO):
    return rules.answer(index, q[0], q[1], *velocity, reference,
                        rules.torque if applied is None else applied)


def test_a_new_sample_is_answered_with_the_laws_torque():
    rules = _rules()
    assert _answer(rules, 0, applied=ZERO) == answer.ANSWERED
    assert rules.torque == pytest.approx(PD_FIRST, rel=1e-12)
    assert rules.last_index == 0


def test_a_repeated_sample_is_answered_again_without_computing():
    rules = _rules()
    _answer(rules, 0, applied=ZERO)
    observers = [(o.z1, o.z2, o.z3) for o in rules.controller.observers]
    assert _answer(rules, 0, q=(1.0, 1.0)) == answer.REPEAT
    assert rules.torque == pytest.approx(PD_FIRST, rel=1e-12)
    assert [(o.z1, o.z2, o.z3) for o in rules.controller.observers] == observers


@pytest.mark.parametrize("index", [0, 1, -1])
def test_a_sample_older_than_the_last_answered_or_before_0_is_refused(index):
    rules = _rules()
    if index >= 0:
        _answer(rules, 1, applied=ZERO)  # index 1 answers first; 0 is older, 1 a repeat
    expected = answer.REPEAT if index == 1 else answer.BACKWARDS
    assert _answer(rules, index) == expected
    assert rules.last_index == (1 if index >= 0 else -1)


def test_without_its_reference_a_sample_waits_and_is_answered_when_it_comes():
    rules = _rules()
    assert _answer(rules, 0, reference=None, applied=ZERO) == answer.WAIT
    assert rules.last_index == -1 and rules.torque == ZERO
    assert _answer(rules, 0, applied=ZERO) == answer.ANSWERED
    assert rules.torque == pytest.approx(PD_FIRST, rel=1e-12)


def test_the_period_is_the_time_since_the_sample_answered_before():
    rules, alone = _rules(), AdrcController(GAINS, dt=DT)
    _answer(rules, 0, applied=ZERO)
    alone.compute(*Q, REF, DT, ZERO)
    _answer(rules, 3, q=(0.41, -0.11), applied=PD_FIRST)  # samples 1 and 2 never came
    assert rules.torque == alone.compute(0.41, -0.11, REF, 3 * DT, PD_FIRST)


def test_leaving_the_limits_latches_zero_torque_and_a_pending_switch_never_acts():
    rules = _rules(enforce=True)
    assert _answer(rules, 0, applied=ZERO) == answer.ANSWERED
    rules.switch_at_next_sample("sm_adrc")
    assert _answer(rules, 1, q=(0.4, 0.2)) == answer.FAULTED  # knee above 0.1 rad
    assert rules.torque == ZERO and "knee" in rules.safety.fault
    assert rules.safety.fault_time == pytest.approx(0.001)
    assert _answer(rules, 2) == answer.SAFE_OFF  # back in range: still latched
    assert rules.torque == ZERO and rules.last_index == 2
    assert rules.controller.controller_type == "pd_adrc"


def test_a_speed_above_its_limit_latches_too():
    rules = _rules(enforce=True)
    assert _answer(rules, 0, applied=ZERO, velocity=(0.0, -8.5)) == answer.FAULTED
    assert "speed" in rules.safety.fault


def test_limits_that_are_not_enforced_never_cut_the_torque():
    rules = _rules(enforce=False)
    assert _answer(rules, 0, q=(3.0, 3.0), applied=ZERO, velocity=(50.0, 50.0)) == \
        answer.ANSWERED
    assert rules.safety.fault is None


def _switch_at_sample_1(blend_time: float):
    """Rules switched from pd_adrc to sm_adrc at sample 1; what each law alone answers
    there (controllers given the same applied torque)."""
    gains = replace(GAINS, switch_blend_time=blend_time)
    rules = AnswerRules(AdrcController(gains, "pd_adrc", dt=DT), SafetyMonitor(LIMITS, False),
                        DT)
    pd = AdrcController(gains, dt=DT)
    # the new law alone: sm_adrc has no state of its own and the observers take the same
    # applied torque, so one on it from the start answers as the switched law does
    sm = AdrcController(gains, "sm_adrc", dt=DT)
    _answer(rules, 0, applied=ZERO)
    before = pd.compute(*Q, REF, DT, ZERO)
    sm.compute(*Q, REF, DT, ZERO)
    rules.switch_at_next_sample("sm_adrc")
    assert rules.controller.controller_type == "pd_adrc"  # not before the next sample
    code = _answer(rules, 1, q=(0.401, -0.1))
    return rules, code, pd.compute(0.401, -0.1, REF, DT, before), \
        sm.compute(0.401, -0.1, REF, DT, before)


def test_a_switch_acts_at_the_next_sample_and_the_torque_blends_from_the_old_laws():
    """With switch.blend_time T the answer moves dt / T of the way per sample (the handover
    h0 = old - new shrinking by |h0| dt / T, well below the bumpless bound here)."""
    rules, code, pd_alone, sm_alone = _switch_at_sample_1(0.1)
    assert code == answer.SWITCHED and rules.controller.controller_type == "sm_adrc"
    assert rules.torque == pytest.approx(
        tuple(p + 0.01 * (s - p) for p, s in zip(pd_alone, sm_alone, strict=True)), rel=1e-12)
    assert _answer(rules, 2, q=(0.402, -0.1)) == answer.ANSWERED  # reported once


def test_the_torque_step_is_the_answer_less_what_the_old_law_alone_would_answer():
    rules, _, pd_alone, sm_alone = _switch_at_sample_1(0.1)
    assert rules.torque_step == (rules.torque[0] - pd_alone[0], rules.torque[1] - pd_alone[1])
    assert rules.torque_step == pytest.approx(
        tuple(0.01 * (s - p) for p, s in zip(pd_alone, sm_alone, strict=True)), rel=1e-9)


def test_without_a_blend_time_the_step_is_the_jump_between_the_laws_up_to_the_bound():
    """The laws differ by more than 50 N m here: with T = 0 the answer moves towards the new
    law by BUMPLESS_STEP at this sample, not by the whole jump."""
    rules, _, pd_alone, sm_alone = _switch_at_sample_1(0.0)
    jump = (sm_alone[0] - pd_alone[0], sm_alone[1] - pd_alone[1])
    assert max(abs(step) for step in jump) > 50.0
    assert rules.torque_step == pytest.approx(
        tuple(math.copysign(min(abs(j), BUMPLESS_STEP), j) for j in jump), rel=1e-9)


def test_a_switch_to_the_law_in_force_causes_no_step():
    rules = _rules()
    _answer(rules, 0, applied=ZERO)
    rules.switch_at_next_sample("pd_adrc")
    assert _answer(rules, 1, q=(0.401, -0.1)) == answer.SWITCHED
    assert rules.torque_step == ZERO and not rules.controller.blending


def test_a_switch_at_the_first_sample_chooses_the_starting_law_and_causes_no_step():
    rules = _rules()
    rules.switch_at_next_sample("sm_adrc")
    assert _answer(rules, 0, applied=ZERO) == answer.SWITCHED
    assert rules.torque == pytest.approx(SM_FIRST, rel=1e-12)
    assert rules.torque_step == ZERO


def test_of_two_switch_requests_before_a_sample_the_last_wins():
    rules = _rules()
    rules.switch_at_next_sample("sm_adrc")
    rules.switch_at_next_sample("pd_adrc")
    assert _answer(rules, 0, applied=ZERO) == answer.SWITCHED
    assert rules.torque == pytest.approx(PD_FIRST, rel=1e-12)


def test_a_non_finite_input_fails_the_sample_and_changes_nothing():
    rules = _rules()
    _answer(rules, 0, applied=ZERO)
    rules.switch_at_next_sample("sm_adrc")
    assert _answer(rules, 1, q=(math.nan, -0.1)) == answer.FAILED
    assert isinstance(rules.error, NonFiniteInputError)
    assert rules.last_index == 0 and rules.torque == pytest.approx(PD_FIRST, rel=1e-12)
    # the plant asks again: the sample is computed now, the switch reported with it
    assert _answer(rules, 1, q=(0.401, -0.1)) == answer.SWITCHED
    assert rules.last_index == 1
    # the step is still the one the switch caused: the blend's first sample, small
    alone = AdrcController(GAINS, dt=DT)
    alone.compute(*Q, REF, DT, ZERO)
    pd_alone = alone.compute(0.401, -0.1, REF, DT, PD_FIRST)
    assert rules.torque_step == pytest.approx(
        (rules.torque[0] - pd_alone[0], rules.torque[1] - pd_alone[1]), rel=1e-12)
    assert max(abs(step) for step in rules.torque_step) < 5.0


def test_a_non_finite_applied_torque_fails_the_sample_too():
    rules = _rules()
    assert _answer(rules, 0, applied=(math.inf, 0.0)) == answer.FAILED
    assert rules.last_index == -1
