"""The controller: PD-ADRC's and SM-ADRC's poles and torques, and for every law the
saturation, the rules, the switch and its blend, the state and the linear part, refusals."""
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from exo_common.params import ParameterError
from exo_controller.adrc import BUMPLESS_STEP, AdrcController, AdrcGains, ControllerConfig
from exo_controller.errors import DivergenceError, NonFiniteInputError, TimeWentBackwardsError
from exo_controller.eso import DiscreteESO
from exo_plant.model import ExoskeletonModel, PlantParams

DT = 0.001
STEP = (1.0, 0.0, 0.0, 1.0, 0.0, 0.0)  # yd = 1 on both joints, at rest
LAWS = ("pd_adrc", "sm_adrc", "st_adrc", "computed_torque", "pid")
NEW_LAWS = ("st_adrc", "computed_torque", "pid")


def _double_integrators(controller, b, steps, reference=STEP):
    """Run the controller on two decoupled y'' = b_i u_i; return y per sample."""
    y, dy = [0.0, 0.0], [0.0, 0.0]
    history = []
    for _ in range(steps):
        history.append(tuple(y))
        u = controller.compute(y[0], y[1], reference, DT)
        for i in (0, 1):
            y[i], dy[i] = y[i] + DT * dy[i] + 0.5 * DT * DT * b[i] * u[i], dy[i] + DT * b[i] * u[i]
    return np.array(history)


def test_pd_adrc_with_exact_b0_gives_closed_loop_poles_at_minus_wc():
    """Step response of y'' = b u: critically damped at -wc, 1 - (1 + wc t) e^(-wc t)."""
    wc, b = 10.0, (2.0, 0.5)
    gains = AdrcGains(b0_mode="scalar", b0=b, kp=(wc * wc,) * 2, kd=(2 * wc,) * 2,
                      eso_bandwidth=(10 * wc,) * 2)
    y = _double_integrators(AdrcController(gains, "pd_adrc"), b, 1500)
    t = np.arange(1500) * DT
    expected = 1.0 - (1.0 + wc * t) * np.exp(-wc * t)
    # the observer (10x faster) and the 1 ms sampling shift the response by O(wc dt)
    assert np.max(np.abs(y[:, 0] - expected)) < 0.02
    assert np.max(np.abs(y[:, 1] - expected)) < 0.02


def test_pd_adrc_response_is_not_that_of_another_bandwidth():
    """The check above can fail: poles at -2 wc give a clearly different response."""
    wc, b = 10.0, (2.0, 0.5)
    gains = AdrcGains(b0_mode="scalar", b0=b, kp=((2 * wc) ** 2,) * 2, kd=(4 * wc,) * 2,
                      eso_bandwidth=(10 * wc,) * 2)
    y = _double_integrators(AdrcController(gains, "pd_adrc"), b, 1500)
    t = np.arange(1500) * DT
    assert np.max(np.abs(y[:, 0] - (1.0 - (1.0 + wc * t) * np.exp(-wc * t)))) > 0.1


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("b0_mode", ["scalar", "inertia"])
def test_torque_is_saturated_and_the_eso_receives_the_applied_torque(b0_mode, law):
    limit = (2.0, 1.0)
    gains = AdrcGains(b0_mode=b0_mode, b0=(2.0, 3.0), torque_limit=limit)
    controller = AdrcController(gains, law)
    nominal = ExoskeletonModel(controller.nominal.params)
    manual = [DiscreteESO(w0, "zoh") for w0 in gains.eso_bandwidth]
    q = [0.0, 0.0]
    v_applied = (0.0, 0.0)
    for k in range(300):
        q = [0.3 * math.sin(0.01 * k), -0.2 * math.sin(0.02 * k)]
        u = controller.compute(q[0], q[1], STEP, DT)
        assert abs(u[0]) <= limit[0] and abs(u[1]) <= limit[1]
        for i in (0, 1):
            if k == 0:
                manual[i].reset(q[i])
            else:
                manual[i].update(q[i], v_applied[i], DT)
        if b0_mode == "scalar":
            v_applied = (2.0 * u[0], 3.0 * u[1])
        else:
            v_applied = tuple(np.linalg.solve(nominal.mass_matrix(q), u))
    assert controller.saturated_ticks[0] > 250 and controller.saturated_ticks[1] > 250
    for ours, theirs in zip(controller.observers, manual, strict=False):
        assert (ours.z1, ours.z2, ours.z3) == pytest.approx((theirs.z1, theirs.z2, theirs.z3),
                                                            rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("old, new", [("pd_adrc", "sm_adrc")]
                         + [("pd_adrc", law) for law in NEW_LAWS]
                         + [(law, "pd_adrc") for law in NEW_LAWS])
def test_switching_the_law_keeps_the_observer_state(old, new):
    gains = AdrcGains(torque_limit=(1e6, 1e6))  # the torques differ, not their limits
    kept, switched = AdrcController(gains, old), AdrcController(gains, old)
    for k in range(500):
        q = (0.1 * math.sin(0.01 * k), -0.1 * math.cos(0.01 * k))
        kept.compute(*q, STEP, DT)
        switched.compute(*q, STEP, DT)
    assert switched.switch(new)
    assert switched.controller_type == new
    q = (0.1, -0.1)
    u_old, u_new = kept.compute(*q, STEP, DT), switched.compute(*q, STEP, DT)
    for a, b in zip(kept.observers, switched.observers, strict=False):
        assert (a.z1, a.z2, a.z3) == (b.z1, b.z2, b.z3)
    assert u_old != u_new


def test_an_unknown_law_is_refused_and_the_running_law_continues():
    controller = AdrcController(AdrcGains(), "sm_adrc")
    with pytest.raises(ParameterError, match="^controller_type: expected one of 'pd_adrc', "
                                             "'sm_adrc', 'st_adrc', 'computed_torque', "
                                             "'pid', got 'lqr'$"):
        controller.switch("lqr")
    assert controller.controller_type == "sm_adrc"


@pytest.mark.parametrize("gain, value, name", [
    ("kp", (-1.0, 600.0), "pd.kp"), ("eso_bandwidth", (98.0, 0.0), "eso.bandwidth"),
    ("sm_c", (0.0, 0.01), "sm.c"), ("b0", (math.nan, 1.0), "b0"),
    ("sm_switching", "smooth", "sm.switching"), ("torque_limit", (1.0,), "torque_limit"),
    ("pd_feedforward", "yes", "pd.feedforward"), ("st_c", (0.0, 1.0), "st.c"),
    ("st_k1", (1.0, -1.0), "st.k1"), ("st_k2", (0.0, 1.0), "st.k2"),
    ("st_boundary_layer", (0.0, 1.0), "st.boundary_layer"), ("ct_kp", (0.0, 1.0), "ct.kp"),
    ("ct_kd", (-1.0, 1.0), "ct.kd"), ("pid_kp", (0.0, 1.0), "pid.kp"),
    ("pid_ki", (1.0, -1.0), "pid.ki"), ("pid_kd", (math.inf, 1.0), "pid.kd"),
    ("pid_tracking_time", (0.0, 1.0), "pid.tracking_time"),
    ("switch_blend_time", -0.1, "switch.blend_time"),
])
def test_invalid_gains_are_refused_with_a_message_naming_the_gain(gain, value, name):
    with pytest.raises(ParameterError) as caught:
        AdrcGains(**{gain: value}).validate()
    assert caught.value.name == name


def _running(law: str) -> AdrcController:
    """A controller a few samples into a run, its law's own states not zero."""
    controller = AdrcController(AdrcGains(), law)
    for k in range(5):
        controller.compute(0.01 * k, -0.01 * k, STEP, DT)
    return controller


@pytest.mark.parametrize("law", LAWS)
def test_dt_zero_returns_the_previous_torque_and_changes_nothing(law):
    controller = _running(law)
    first = controller.compute(0.01, 0.0, STEP, DT)
    state = controller.state()
    assert controller.compute(0.5, 0.5, STEP, 0.0) == first
    assert controller.state() == state


@pytest.mark.parametrize("law", LAWS)
def test_negative_dt_raises_and_changes_nothing(law):
    controller = _running(law)
    state = controller.state()
    with pytest.raises(TimeWentBackwardsError, match="dt: expected >= 0, got -0.001"):
        controller.compute(0.1, 0.0, STEP, -DT)
    assert controller.state() == state


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("bad", [(math.nan, 0.0, STEP, DT), (0.0, math.inf, STEP, DT),
                                 (0.0, 0.0, (1.0, math.nan, 0.0, 1.0, 0.0, 0.0), DT),
                                 (0.0, 0.0, STEP, math.nan)])
def test_non_finite_input_raises_and_changes_nothing(bad, law):
    controller = _running(law)
    state = controller.state()
    with pytest.raises(NonFiniteInputError):
        controller.compute(*bad)
    assert controller.state() == state


def test_first_call_initialises_the_observers_at_the_measurement():
    controller = AdrcController(AdrcGains(), "sm_adrc")
    controller.compute(0.3, -0.4, STEP, DT)
    assert [(o.z1, o.z2, o.z3) for o in controller.observers] == [(0.3, 0.0, 0.0),
                                                                  (-0.4, 0.0, 0.0)]


@pytest.mark.parametrize("switching, s, expected", [
    ("sign", 0.3, 1.0), ("sign", -0.3, -1.0), ("sign", 0.0, 0.0), ("sat", 0.3, 0.6),
    ("sat", -3.0, -1.0), ("sat", 3.0, 1.0), ("tanh", 0.3, math.tanh(0.6)),
])
def test_sm_adrc_switching_functions(switching, s, expected):
    """u0 = (|yd''| + K + c|e'|) sw(s) with e = 0, so s = e' (phi = 0.5)."""
    gains = AdrcGains(sm_switching=switching, sm_boundary_layer=(0.5, 0.5), sm_K=(2.0, 2.0),
                      b0_mode="scalar", b0=(1.0, 1.0))
    controller = AdrcController(gains, "sm_adrc")
    reference = (0.0, s, 4.0, 0.0, s, 4.0)  # yd' = s, observer at rest: e' = s
    u = controller.compute(0.0, 0.0, reference, DT)
    assert u[0] == pytest.approx((4.0 + 2.0 + gains.sm_c[0] * abs(s)) * expected)


def test_controller_config_reads_dotted_parameters():
    config = ControllerConfig.from_params({"pd.kp": [100.0, 200.0], "controller_type": "sm_adrc",
                                           "nominal_model.m2": 4.0})
    assert config.gains.kp == (100.0, 200.0)
    assert config.controller_type == "sm_adrc"
    assert config.nominal_model.m2 == 4.0


def test_the_observer_takes_the_torque_the_plant_reports_it_applied():
    """When a command missed its tick the plant held the old one; the ESO must see that."""
    own, told = AdrcController(AdrcGains(), "pd_adrc"), AdrcController(AdrcGains(), "pd_adrc")
    for controller in (own, told):
        controller.compute(0.1, -0.1, STEP, DT)
    held = (0.0, 0.0)
    own.compute(0.1, -0.1, STEP, DT)
    told.compute(0.1, -0.1, STEP, DT, applied=held)
    reference = AdrcController(AdrcGains(), "pd_adrc")
    reference.compute(0.1, -0.1, STEP, DT)
    reference.torque = held  # as if it had commanded zero torque
    reference.compute(0.1, -0.1, STEP, DT)
    assert [o.z2 for o in told.observers] == [o.z2 for o in reference.observers]
    assert [o.z2 for o in own.observers] != [o.z2 for o in told.observers]


def test_a_non_finite_applied_torque_raises():
    controller = AdrcController(AdrcGains(), "pd_adrc")
    controller.compute(0.0, 0.0, STEP, DT)
    with pytest.raises(NonFiniteInputError):
        controller.compute(0.0, 0.0, STEP, DT, applied=(math.nan, 0.0))


def test_retune_changes_a_gain_from_the_next_tick_and_keeps_the_observers():
    controller = AdrcController(AdrcGains(), "pd_adrc")
    controller.compute(0.1, -0.1, STEP, DT)
    z = [(o.z1, o.z2, o.z3) for o in controller.observers]
    controller.retune("pd.kp", [100.0, 200.0])
    controller.retune("eso.bandwidth", [50.0, 60.0])
    assert controller.gains.kp == (100.0, 200.0)
    assert [o.bandwidth for o in controller.observers] == [50.0, 60.0]
    assert [(o.z1, o.z2, o.z3) for o in controller.observers] == z


@pytest.mark.parametrize("parameter, value", [("pd.kp", [-1.0, 1.0]), ("b0_mode", "scalar"),
                                              ("eso.discretization", "euler"), ("nonsense", 1),
                                              ("torque_limit", [600.0, 600.0])])
def test_retune_refuses_invalid_or_structural_changes(parameter, value):
    controller = AdrcController(AdrcGains(), "pd_adrc")
    with pytest.raises(ParameterError):
        controller.retune(parameter, value)
    assert controller.gains == AdrcGains()


def test_retune_refuses_a_bandwidth_that_makes_an_euler_observer_unstable():
    gains = replace(AdrcGains(), eso_discretization="euler")
    controller = AdrcController(gains, "pd_adrc", dt=DT)
    with pytest.raises(ParameterError, match="w0 \\* dt < 2"):
        controller.retune("eso.bandwidth", [2.0 / DT, 98.0])
    assert controller.gains == gains
    controller.retune("eso.bandwidth", [1.9 / DT, 98.0])
    assert controller.gains.eso_bandwidth == (1.9 / DT, 98.0)


@pytest.mark.parametrize("law", LAWS)
def test_a_diverged_observer_raises_instead_of_returning_a_torque(law):
    controller = AdrcController(AdrcGains(), law)
    controller.compute(0.0, 0.0, STEP, DT)
    controller.observers[0].z2 = math.inf  # every law uses the speed estimate
    with pytest.raises(DivergenceError,
                       match=f"^{law} torque is not finite .observer state .* reset"):
        controller.compute(0.0, 0.0, STEP, DT)


def _gains(**changes) -> AdrcGains:
    """Every gain given here, not taken from the dataclass defaults; ``changes`` on top."""
    explicit = dict(b0_mode="scalar", b0=(0.5, 2.0), eso_bandwidth=(98.0, 98.0),
                    eso_discretization="zoh", kp=(4.0, 9.0), kd=(2.0, 3.0), sm_K=(3.0, 5.0),
                    sm_c=(2.0, 0.5), sm_switching="sign", sm_boundary_layer=(1.0, 1.0),
                    torque_limit=(500.0, 500.0))
    return AdrcGains(**(explicit | changes))


TEXTBOOK = PlantParams(variant="textbook")


def test_the_first_pd_adrc_torque_is_the_law_at_the_measured_position():
    """First call: z = (q, 0, 0), so u_i = (kp_i (yd_i - q_i) + kd_i yd'_i) / b0_i."""
    controller = AdrcController(_gains(), "pd_adrc", TEXTBOOK)
    u = controller.compute(0.1, -0.2, (0.3, 0.5, 7.0, -0.6, -0.25, 9.0), DT)
    assert u == pytest.approx(((4.0 * 0.2 + 2.0 * 0.5) / 0.5,        # 3.6
                               (9.0 * -0.4 + 3.0 * -0.25) / 2.0),    # -2.175
                              rel=1e-12)


def test_the_first_sm_adrc_torque_is_the_law_at_the_measured_position():
    """First call: e = yd - q, e' = yd', s = e' + c e, u0 = (|yd''| + K + c |e'|) sign(s).
    Each joint's s has the sign of c e, not of e', so the surface's slope is tested."""
    controller = AdrcController(_gains(), "sm_adrc", TEXTBOOK)
    u = controller.compute(1.0, 0.0, (0.0, 1.0, 4.0, 0.5, -0.1, -2.0), DT)
    # hip: s = 1 + 2 (-1) < 0, u0 = -(4 + 3 + 2 * 1); knee: s = -0.1 + 0.5 * 0.5 > 0,
    # u0 = 2 + 5 + 0.5 * 0.1
    assert u == pytest.approx((-9.0 / 0.5, 7.05 / 2.0), rel=1e-12)


def test_in_inertia_mode_the_torque_is_the_nominal_inertia_times_the_acceleration():
    """u = M_hat(q) v, with M_hat from the controller's own nominal model."""
    nominal = PlantParams(variant="textbook", m2=5.0, I2=0.1)
    controller = AdrcController(_gains(b0_mode="inertia"), "pd_adrc", nominal)
    q, reference = (0.1, -0.7), (0.3, 0.5, 0.0, -0.6, -0.25, 0.0)
    u = controller.compute(*q, reference, DT)
    v = (4.0 * 0.2 + 2.0 * 0.5, 9.0 * 0.1 + 3.0 * -0.25)
    np.testing.assert_allclose(u, ExoskeletonModel(nominal).mass_matrix(q) @ v, rtol=1e-12)


@given(st.floats(-100.0, 100.0), st.floats(-100.0, 100.0), st.floats(-3.2, 3.2))
def test_in_inertia_mode_the_observer_input_is_the_inverse_inertia_times_the_torque(u1, u2, q2):
    controller = AdrcController(_gains(b0_mode="inertia"), "pd_adrc", TEXTBOOK)
    v = controller.acceleration_input(u1, u2, q2)
    m = ExoskeletonModel(TEXTBOOK).mass_matrix((0.0, q2))
    np.testing.assert_allclose(m @ v, (u1, u2), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("position", range(11))
def test_every_input_is_checked_for_a_non_finite_value(position, law):
    """q1, q2, dt, the six reference values and the two applied torques, one at a time."""
    controller = AdrcController(_gains(), law, TEXTBOOK)
    controller.compute(0.0, 0.0, STEP, DT)
    inputs = [0.0, 0.0, DT, *STEP, 0.0, 0.0]
    inputs[position] = math.nan
    q1, q2, dt, *rest = inputs
    with pytest.raises(NonFiniteInputError, match="non-finite input: q="):
        controller.compute(q1, q2, tuple(rest[:6]), dt, applied=tuple(rest[6:]))


@pytest.mark.parametrize("signs", [(1.0, -1.0), (-1.0, 1.0)])
def test_a_torque_exactly_at_its_limit_passes_and_a_larger_one_is_clamped_and_counted(signs):
    gains = _gains(b0=(1.0, 1.0), kp=(1.0, 1.0), kd=(0.0, 0.0), torque_limit=(2.0, 3.0))
    at_limit = AdrcController(gains, "pd_adrc", TEXTBOOK)
    # first call: u = kp (yd - q) / b0 = yd with q = 0
    assert at_limit.compute(0.0, 0.0, (2.0 * signs[0], 0, 0, 3.0 * signs[1], 0, 0), DT) == \
        (2.0 * signs[0], 3.0 * signs[1])
    assert at_limit.saturated_ticks == [0, 0]
    beyond = AdrcController(gains, "pd_adrc", TEXTBOOK)
    assert beyond.compute(0.0, 0.0, (9.0 * signs[0], 0, 0, -9.0 * signs[0], 0, 0), DT) == \
        (2.0 * signs[0], -3.0 * signs[0])
    assert beyond.saturated_ticks == [1, 1]


def test_reset_forgets_the_observers_the_torque_and_the_counts_and_keeps_the_law():
    controller = AdrcController(_gains(torque_limit=(1.0, 1.0)), "sm_adrc", TEXTBOOK)
    for k in range(5):
        controller.compute(0.01 * k, -0.01 * k, STEP, DT)
    controller.reset()
    assert controller.torque == (0.0, 0.0) and controller.saturated_ticks == [0, 0]
    assert controller.controller_type == "sm_adrc"
    controller.compute(0.3, -0.4, STEP, DT)  # the first call again: observers at q
    assert [(o.z1, o.z2, o.z3) for o in controller.observers] == [(0.3, 0.0, 0.0),
                                                                  (-0.4, 0.0, 0.0)]


def test_an_unstable_euler_observer_is_refused_when_the_controller_is_made():
    message = (r"^eso.bandwidth: with eso.discretization euler, expected w0 \* dt < 2 "
               r"\(the observer's poles are at 1 - w0 dt\), got w0 \* dt = 3$")
    gains = _gains(eso_discretization="euler", eso_bandwidth=(3000.0, 98.0))
    with pytest.raises(ParameterError, match=message):
        AdrcController(gains, "pd_adrc", TEXTBOOK, dt=DT)
    with pytest.raises(ParameterError, match=message):
        ControllerConfig.from_params({"dt": DT, "eso.discretization": "euler",
                                      "eso.bandwidth": [3000.0, 98.0]})


def test_a_controller_from_its_config_has_the_configured_law_period_observers_and_model():
    config = ControllerConfig.from_params({
        "controller_type": "sm_adrc", "dt": 0.002, "eso.discretization": "euler",
        "eso.bandwidth": [50.0, 60.0], "nominal_model.variant": "textbook",
        "nominal_model.m2": 4.0})
    assert config.dt == 0.002
    controller = AdrcController.from_config(config)
    assert (controller.controller_type, controller.period) == ("sm_adrc", 0.002)
    assert [(o.bandwidth, o.discretization) for o in controller.observers] == \
        [(50.0, "euler"), (60.0, "euler")]
    assert controller.nominal.params == config.nominal_model
    assert config.nominal_model.m2 == 4.0


@pytest.mark.parametrize("parameter", ["torque_limit", "nonsense"])
def test_retune_names_a_parameter_it_cannot_change(parameter):
    controller = AdrcController(_gains(), "pd_adrc", TEXTBOOK)
    with pytest.raises(ParameterError, match=f"^{parameter}: cannot be changed while running$"):
        controller.retune(parameter, [1.0, 1.0])


def test_retune_takes_a_string_gain():
    controller = AdrcController(_gains(), "sm_adrc", TEXTBOOK)
    controller.retune("sm.switching", "tanh")
    assert controller.gains.sm_switching == "tanh"


@pytest.mark.parametrize("law", LAWS)
def test_a_state_taken_back_gives_the_same_next_torque_and_state(law):
    """state() holds everything compute() uses, the law's own states included."""
    running = _running(law)
    copy = AdrcController(AdrcGains(), law)
    copy.set_state(running.state())
    assert copy.state() == running.state()
    q, applied = (0.06, -0.04), (3.0, -2.0)
    assert copy.compute(*q, STEP, DT, applied) == running.compute(*q, STEP, DT, applied)
    assert copy.state() == running.state()


@pytest.mark.parametrize("law, states", [("pd_adrc", 0), ("sm_adrc", 0), ("st_adrc", 2),
                                         ("computed_torque", 0), ("pid", 2)])
def test_the_state_is_the_observers_q2_the_torque_then_the_laws_own(law, states):
    controller = _running(law)
    hip, knee = controller.observers
    state = controller.state()
    assert len(state) == 9 + states + 2
    assert state[:9] == (hip.z1, hip.z2, hip.z3, knee.z1, knee.z2, knee.z3, -0.04,
                         *controller.torque)
    assert state[-2:] == controller._intended  # the law's last request, the anti-windup's


REFERENCE = (0.2, 0.3, -1.0, -0.4, -0.5, 2.0)
NEXT = (0.2, -0.4, 1.5, -0.5)  # the next sample's (q1, q2, applied)


def _on_the_surface(law: str, **gains):
    """A controller whose law's own states are not zero, the state it has, and a
    reference for which its next sample NEXT lands on e = e' = 0 (s = 0) after the
    observers' update."""
    controller = AdrcController(AdrcGains(**gains), law, TEXTBOOK)
    for k in range(20):
        controller.compute(0.2 + 0.001 * k, -0.4 - 0.001 * k, REFERENCE, DT)
    state = controller.state()
    q1, q2, *applied = NEXT
    controller.compute(q1, q2, REFERENCE, DT, tuple(applied))
    hip, knee = controller.observers
    return controller, state, (hip.z1, hip.z2, REFERENCE[2], knee.z1, knee.z2, REFERENCE[5])


def _jacobian(controller: AdrcController, state, reference, step: float) -> np.ndarray:
    """Central differences of (torque, next state) of compute() from ``state`` with respect
    to the state and the inputs NEXT (q1, q2, applied)."""
    base = np.array(state + NEXT)
    n = len(state)

    def outcome(x):
        controller.set_state(tuple(x[:n]))
        torque = controller.compute(x[n], x[n + 1], reference, DT, (x[n + 2], x[n + 3]))
        return np.array(torque + controller.state())

    columns = []
    for i in range(len(base)):
        delta = np.zeros(len(base))
        delta[i] = step
        columns.append((outcome(base + delta) - outcome(base - delta)) / (2 * step))
    return np.array(columns).T


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("b0_mode", ["scalar", "inertia"])
def test_the_linear_part_is_differentiable_where_s_is_0(law, b0_mode):
    """Central differences with steps 1e-6 and 1e-7 agree: the derivative the linear
    analysis takes is that of a smooth map."""
    controller, state, reference = _on_the_surface(law, b0_mode=b0_mode)
    linear, _ = controller.linear_part()
    coarse, fine = (_jacobian(linear, state, reference, step) for step in (1e-6, 1e-7))
    assert np.max(np.abs(coarse)) > 1.0
    np.testing.assert_allclose(fine, coarse, rtol=1e-5, atol=1e-7 * np.max(np.abs(coarse)))


@pytest.mark.parametrize("law, gains", [("sm_adrc", {"sm_switching": "sign"}),
                                        ("st_adrc", {})])
def test_a_sliding_law_itself_is_not_differentiable_where_s_is_0(law, gains):
    """What the check above would find without the linear part."""
    controller, state, reference = _on_the_surface(law, **gains)
    coarse, fine = (_jacobian(controller, state, reference, step) for step in (1e-6, 1e-7))
    assert np.max(np.abs(fine - coarse)) > 1.0


@pytest.mark.parametrize("law, what", [
    ("pd_adrc", "pd_adrc without torque limit"),
    ("computed_torque", "computed_torque without torque limit"),
    ("pid", "pid without torque limit"),
    ("sm_adrc", "sm_adrc without torque limit; u0 = (|yd''| + K + c |e'|) sat(s) analysed "
                "as (|yd''| + K) s / phi with phi = [0.5, 1.0] (the equivalent linear part "
                "on the sliding surface)"),
])
def test_the_linear_part_says_what_was_analysed(law, what):
    copy, said = AdrcController(AdrcGains(), law).linear_part()
    assert said == what
    assert copy.gains.torque_limit == (1e9, 1e9) and copy.controller_type == law


@pytest.mark.parametrize("law", ["st_adrc", "pid"])
def test_a_laws_own_states_start_at_zero_when_it_becomes_active(law):
    controller = _running(law)
    assert controller.state()[9:11] != (0.0, 0.0)
    controller.switch("pd_adrc")
    controller.compute(0.05, -0.05, STEP, DT)
    controller.switch(law)
    assert controller.state()[9:11] == (0.0, 0.0)


@pytest.mark.parametrize("law", ["st_adrc", "pid"])
def test_reset_forgets_the_laws_own_states(law):
    controller = _running(law)
    controller.reset()
    assert controller.state()[9:11] == (0.0, 0.0)


def test_switching_to_the_law_in_force_changes_nothing():
    controller = _running("pid")
    state = controller.state()
    assert not controller.switch("pid")
    assert controller.state() == state and not controller.blending


def _q(k: int) -> tuple[float, float]:
    return 0.1 * math.sin(0.01 * k), -0.1 * math.cos(0.01 * k)


def _switched_and_alone(old: str, new: str, blend_time: float, b0_mode: str = "scalar"):
    """Controllers run alike for 50 samples on ``old``: one then switched to ``new``, one
    staying on ``old``, and one on ``new`` alone from the switched one's observers (its own
    states at zero, as a law that becomes active has them)."""
    gains = AdrcGains(b0_mode=b0_mode, torque_limit=(1e6, 1e6), switch_blend_time=blend_time)
    switched, staying = AdrcController(gains, old), AdrcController(gains, old)
    for k in range(50):
        for controller in (switched, staying):
            controller.compute(*_q(k), STEP, DT)
    alone = AdrcController(gains, new)
    state = switched.state()
    own = len(alone.law.state())
    alone.set_state(state[:9] + (0.0,) * own + state[9 + own:])
    switched.switch(new)
    return switched, staying, alone


def _handover(old: str, new: str, blend_time: float, samples: int, b0_mode: str = "scalar"):
    """Per sample j = 1.. from a switch: (j, the switched controller's answer, the new law
    alone's, h0 = the old law's answer less the new law's at j = 1, the switched one)."""
    switched, staying, alone = _switched_and_alone(old, new, blend_time, b0_mode)
    applied = switched.torque
    for j in range(1, samples + 1):
        q = _q(49 + j)
        u_old, u_new = (c.compute(*q, STEP, DT, applied) for c in (staying, alone))
        applied = switched.compute(*q, STEP, DT, applied)
        if j == 1:
            h0 = tuple(o - n for o, n in zip(u_old, u_new, strict=True))
            assert switched.outgoing_torque == u_old
        yield j, applied, u_new, h0, switched


@pytest.mark.parametrize("old, new, b0_mode", [("pid", "st_adrc", "scalar"),
                                               ("pid", "pd_adrc", "scalar"),
                                               ("sm_adrc", "computed_torque", "inertia")])
def test_a_handover_adds_the_old_answer_less_the_new_shrinking_linearly_to_zero(
        old, new, b0_mode):
    """At the j-th sample from the switch u = u_new + h0 (1 - j dt / T), h0 = u_old - u_new
    at the first (each within the bumpless bound per sample here); the new law alone from
    sample T / dt on. All three are given the same applied torque."""
    blend = 2.0
    for j, applied, u_new, h0, switched in _handover(old, new, blend, 2010, b0_mode):
        assert max(abs(h) for h in h0) * DT / blend < BUMPLESS_STEP
        rest = max(0.0, 1.0 - j * DT / blend)
        assert applied == pytest.approx(
            tuple(n + h * rest for n, h in zip(u_new, h0, strict=True)), rel=1e-9, abs=1e-9)
        if abs(j - blend / DT) > 1:  # the last decrement may leave a rounding's remainder
            assert switched.blending == (j < blend / DT)
    assert applied == u_new  # the new law alone from the end of the handover


def test_with_blend_time_0_the_handover_moves_by_the_bumpless_bound_per_sample():
    samples = list(_handover("pid", "st_adrc", 0.0, 299))
    for j, applied, u_new, h0, _ in samples:
        assert max(abs(h) for h in h0) > 10 * BUMPLESS_STEP  # a handover of samples
        expected = tuple(n + math.copysign(max(0.0, abs(h) - j * BUMPLESS_STEP), h)
                         for n, h in zip(u_new, h0, strict=True))
        assert applied == pytest.approx(expected, rel=1e-9, abs=1e-9)
    assert not samples[-1][4].blending


def test_a_pid_handed_over_to_does_not_back_calculate_against_the_handover():
    """Unsaturated, the leg gets the PID's request plus h: nothing falls short, so the
    integral is ki e dt summed, whatever h is."""
    switched, _, _ = _switched_and_alone("pd_adrc", "pid", 0.5)
    applied, integral = switched.torque, [0.0, 0.0]
    for j in range(1, 100):
        q = _q(49 + j)
        applied = switched.compute(*q, STEP, DT, applied)
        for i, (yd, y) in enumerate(((STEP[0], q[0]), (STEP[3], q[1]))):
            integral[i] += DT * switched.gains.pid_ki[i] * (yd - y)
    assert switched.blending
    assert switched.state()[9:11] == pytest.approx(integral, rel=1e-9)


def test_a_switch_during_a_handover_starts_from_that_handovers_answer():
    """pid -> st_adrc, then -> pd_adrc 5 samples later: at that sample the old arrangement
    is st_adrc with its handover, and the answer moves from it by at most the bound."""
    switched, staying, alone = _switched_and_alone("pid", "st_adrc", 0.0)
    applied = switched.torque
    for j in range(1, 6):
        applied = switched.compute(*_q(49 + j), STEP, DT, applied)
    assert switched.blending
    switched.switch("pd_adrc")
    answer = switched.compute(*_q(55), STEP, DT, applied)
    old = switched.outgoing_torque
    assert max(abs(a - o) for a, o in zip(answer, old, strict=True)) <= BUMPLESS_STEP + 1e-9


def test_a_switch_back_before_the_next_sample_cancels_the_pending_one():
    switched, staying, _ = _switched_and_alone("pid", "st_adrc", 0.1)
    switched.switch("pid")
    assert not switched.blending
    q, applied = _q(50), switched.torque
    assert switched.compute(*q, STEP, DT, applied) == staying.compute(*q, STEP, DT, applied)


def test_after_a_switch_the_answer_is_clamped_to_the_torque_limit():
    """The handover adds h to the new law's clamped torque; the answer is clamped again."""
    gains = AdrcGains(b0_mode="scalar", torque_limit=(5.0, 5.0), switch_blend_time=0.1)
    controller = AdrcController(gains, "pid")
    far = (1.0, 0.0, 0.0, -1.0, 0.0, 0.0)
    for _ in range(20):
        controller.compute(0.0, 0.0, far, DT)
    controller.switch("pd_adrc")
    for _ in range(20):
        u = controller.compute(0.0, 0.0, (-1.0, 0.0, 0.0, 1.0, 0.0, 0.0), DT)
        assert all(abs(x) <= 5.0 for x in u)


@pytest.mark.parametrize("parameter, value, field", [
    ("pd.feedforward", True, "pd_feedforward"), ("st.k1", [2.0, 3.0], "st_k1"),
    ("ct.kd", [10.0, 20.0], "ct_kd"), ("pid.ki", [1.0, 2.0], "pid_ki"),
    ("switch.blend_time", 0.05, "switch_blend_time"),
])
def test_retune_changes_a_new_gain_and_keeps_the_laws_own_states(parameter, value, field):
    controller = _running("pid")
    state = controller.state()
    controller.retune(parameter, value)
    assert getattr(controller.gains, field) == (tuple(value) if isinstance(value, list)
                                                else value)
    assert controller.law.gains is controller.gains
    assert controller.state() == state


def test_the_nominal_model_is_scaled_per_link_by_the_mismatch_percentages():
    config = ControllerConfig.from_params({
        "nominal_model.m1": 10.0, "nominal_mismatch.mass": [30.0, -20.0],
        "nominal_mismatch.com": [10.0, 0.0], "nominal_mismatch.inertia": [0.0, 50.0]})
    nominal = config.nominal_model
    assert (nominal.m1, nominal.m2) == pytest.approx((13.0, 3.72 * 0.8), rel=1e-15)
    assert (nominal.r1, nominal.r2) == pytest.approx((0.2338 * 1.1, 0.241), rel=1e-15)
    assert (nominal.I1, nominal.I2) == pytest.approx((0.42, 0.07 * 1.5), rel=1e-15)
    assert (nominal.L1, nominal.g) == (0.54, 9.8)


def test_without_mismatch_the_nominal_model_is_the_plants():
    assert ControllerConfig.from_params({}).nominal_model == PlantParams()


@pytest.mark.parametrize("values, message", [
    ({"nominal_mismatch.mass": [-95.0, 0.0]}, ">= -90"),
    ({"nominal_mismatch.inertia": [0.0, 901.0]}, "<= 900"),
    ({"nominal_model.m1": 500.0, "nominal_mismatch.mass": [900.0, 0.0]},
     "makes nominal_model.m1 leave its range"),
])
def test_a_mismatch_out_of_range_is_refused_naming_it(values, message):
    with pytest.raises(ParameterError, match=message) as caught:
        ControllerConfig.from_params(values)
    assert caught.value.name.startswith("nominal_mismatch.")


def test_b0_is_refused_in_inertia_mode_with_the_reason():
    controller = AdrcController(AdrcGains(b0_mode="inertia"), "pd_adrc")
    with pytest.raises(ParameterError, match="^b0: is not used with b0_mode: inertia"):
        controller.retune("b0", [1.0, 2.0])
    assert controller.gains == AdrcGains(b0_mode="inertia")
    AdrcController(AdrcGains(b0_mode="scalar"), "pd_adrc").retune("b0", [1.0, 2.0])
