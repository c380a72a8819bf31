"""The controller's safety invariants under any sequence of switches, live retunes and
measurements (hypothesis stateful tests over exo_controller.answer's rules):

- every answered torque lies within ``torque_limit``;
- the step a switch itself causes stays within the bumpless bound (BUMPLESS_STEP), however
  switches follow one another;
- a latched fault answers zero for the rest of the run;
- nothing non-finite leaves the controller (so nothing non-finite reaches the integrator).

EXO_INVARIANT_EXAMPLES sets the examples per machine: 2000 in ``make test`` (the default),
fewer in ``make test-fast``.
"""
import math
import os

from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from exo_common.params import ParameterError
from exo_controller import answer
from exo_controller.adrc import BUMPLESS_STEP, AdrcController, AdrcGains
from exo_controller.answer import AnswerRules
from exo_controller.laws import CONTROLLER_TYPES
from exo_controller.safety import PositionDifference, SafetyMonitor, speed_window
from exo_trajectory.limits import JointLimits

DT = 0.001
EXAMPLES = int(os.environ.get("EXO_INVARIANT_EXAMPLES", "2000"))
LIMITS = JointLimits((-0.5, -1.9), (1.2, 0.1), (6.0, 8.0))
# within the specs of each live gain: what a clinician may type
RETUNES = {
    "pd.kp": st.lists(st.floats(1.0, 1e4), min_size=2, max_size=2),
    "pd.kd": st.lists(st.floats(0.0, 300.0), min_size=2, max_size=2),
    "sm.K": st.lists(st.floats(0.0, 500.0), min_size=2, max_size=2),
    "sm.switching": st.sampled_from(["sign", "sat", "tanh"]),
    "st.k1": st.lists(st.floats(0.1, 100.0), min_size=2, max_size=2),
    "st.k2": st.lists(st.floats(0.1, 1000.0), min_size=2, max_size=2),
    "pid.ki": st.lists(st.floats(0.0, 1e5), min_size=2, max_size=2),
    "pid.tracking_time": st.lists(st.floats(1e-4, 1.0), min_size=2, max_size=2),
    "ct.kp": st.lists(st.floats(1.0, 1e4), min_size=2, max_size=2),
    "eso.bandwidth": st.lists(st.floats(20.0, 400.0), min_size=2, max_size=2),
    "b0": st.lists(st.floats(0.05, 10.0), min_size=2, max_size=2),
    "switch.blend_time": st.floats(0.0, 0.5),
}
# a measurement: mostly near the reference, sometimes far, out of range or not finite
ANGLE = st.one_of(st.floats(-0.6, 0.6), st.floats(-3.0, 3.0),
                  st.sampled_from([math.nan, math.inf, -math.inf, 1e300]))
SPEED = st.one_of(st.floats(-3.0, 3.0), st.floats(-30.0, 30.0), st.sampled_from([math.nan]))
TORQUE_LIMITS = st.tuples(st.floats(5.0, 80.0), st.floats(5.0, 40.0))


class ControllerEvents(RuleBasedStateMachine):
    """One controller's answer rules driven by any sequence of events."""

    @initialize(law=st.sampled_from(CONTROLLER_TYPES), b0_mode=st.sampled_from(["scalar",
                                                                              "inertia"]),
                limit=TORQUE_LIMITS, blend=st.sampled_from([0.0, 0.002, 0.1]),
                enforce=st.booleans())
    def start(self, law, b0_mode, limit, blend, enforce):
        gains = AdrcGains(b0_mode=b0_mode, torque_limit=limit, switch_blend_time=blend,
                          sm_switching="sign")
        self.rules = AnswerRules(AdrcController(gains, law, dt=DT),
                                 SafetyMonitor(LIMITS, enforce), DT)
        self.speeds = PositionDifference(speed_window(DT, LIMITS.velocity_max), DT)
        self.index = 0
        self.faulted = False
        self.code = None
        self.t = 0.0

    @rule(law=st.sampled_from(CONTROLLER_TYPES))
    def switch(self, law):
        self.rules.switch_at_next_sample(law)

    @rule(data=st.data(), parameter=st.sampled_from(sorted(RETUNES)))
    def retune(self, data, parameter):
        controller = self.rules.controller
        before = controller.gains
        try:
            controller.retune(parameter, data.draw(RETUNES[parameter]))
        except ParameterError:
            assert controller.gains == before  # refused: nothing changed

    @rule(q1=ANGLE, q2=ANGLE, v1=SPEED, v2=SPEED, with_speed=st.booleans(),
          skip=st.sampled_from([1, 1, 1, 2, 0, -1]))
    def measure(self, q1, q2, v1, v2, with_speed, skip):
        """A sample (the next, a repeat, an older one or one after a lost one); without
        velocities the speeds come from the positions, as the node does."""
        self.index = max(self.index + skip, 0)
        self.t = self.index * DT
        reference = (0.3 * math.sin(self.t), 0.3 * math.cos(self.t), -0.3 * math.sin(self.t),
                     -0.5 + 0.4 * math.sin(self.t), 0.4 * math.cos(self.t),
                     -0.4 * math.sin(self.t))
        if not with_speed and math.isfinite(q1 + q2):
            v1, v2 = self.speeds.speeds(self.index, q1, q2)
        rules = self.rules
        before = rules.torque
        self.code = rules.answer(self.index, q1, q2, v1, v2, reference, rules.torque)
        if self.code == answer.FAILED:
            assert rules.torque == before  # nothing answered, nothing changed
            if not math.isfinite(q1 + q2 + v1 + v2):
                return
            # a finite sample failed: the observers diverged; the node ends the run here
            self.rules.controller.reset()
        if self.code in (answer.FAULTED, answer.SAFE_OFF):
            self.faulted = True

    @invariant()
    def every_answered_torque_lies_within_the_torque_limit(self):
        lim1, lim2 = self.rules.controller.gains.torque_limit
        u1, u2 = self.rules.torque
        assert abs(u1) <= lim1 and abs(u2) <= lim2, (self.rules.torque, (lim1, lim2))

    @invariant()
    def nothing_non_finite_leaves_the_controller(self):
        assert all(math.isfinite(u) for u in self.rules.torque)

    @invariant()
    def a_latched_fault_answers_zero(self):
        if self.faulted:
            assert self.rules.torque == (0.0, 0.0)

    @invariant()
    def a_switch_steps_the_torque_by_at_most_the_bumpless_bound(self):
        if self.code == answer.SWITCHED:
            step = self.rules.torque_step
            assert max(abs(s) for s in step) <= BUMPLESS_STEP * (1 + 1e-9), step


ControllerEvents.TestCase.settings = settings(max_examples=EXAMPLES, stateful_step_count=60)
TestControllerEvents = ControllerEvents.TestCase

