"""PID: the closed loop's characteristic polynomial, the first torque, the anti-windup."""
import numpy as np
import pytest

from exo_common.params import ParameterError
from exo_controller.adrc import AdrcController, AdrcGains
from tests.exo_controller.closed_loop import linear_response, on_double_integrators

M = (2.0, 0.5)  # the double integrators' inertias: m y'' = u
WC = 10.0
STEP = (1.0, 0.0, 0.0, -0.5, 0.0, 0.0)


def _gains(ki_scale: float = 1.0, **changes) -> AdrcGains:
    """A triple pole at -wc: m s^3 + kd s^2 + kp s + ki = m (s + wc)^3."""
    return AdrcGains(**{"b0_mode": "scalar", "b0": (1 / M[0], 1 / M[1]),
                        "pid_kp": tuple(3 * m * WC ** 2 for m in M),
                        "pid_ki": tuple(ki_scale * m * WC ** 3 for m in M),
                        "pid_kd": tuple(3 * m * WC for m in M),
                        "torque_limit": (1e6, 1e6)} | changes)


def _deviation(dt: float, polynomial_ki_scale: float = 1.0) -> float:
    """Largest |e - e_analytic| after a step of the reference, e_analytic the response of
    m e''' + kd e'' + kp e' + ki e = 0 (x = (integral of e, e, e')) from e(0) = e0."""
    gains = _gains()
    steps = int(round(1.5 / dt))
    _, y, _, _ = on_double_integrators(AdrcController(gains, "pid"), gains.b0, dt, steps,
                                       reference=lambda t: STEP)
    e = np.array([STEP[0], STEP[3]]) - y
    worst = 0.0
    for i in (0, 1):
        m, kp, kd = M[i], gains.pid_kp[i], gains.pid_kd[i]
        ki = polynomial_ki_scale * gains.pid_ki[i]
        a = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-ki / m, -kp / m, -kd / m]]
        analytic = linear_response(a, (0.0, e[0, i], 0.0), dt, steps)[:, 1]
        worst = max(worst, np.max(np.abs(e[:, i] - analytic)))
    return worst


@pytest.mark.parametrize("dt", [1e-3, 1e-4])
def test_the_step_response_is_that_of_m_s3_plus_kd_s2_plus_kp_s_plus_ki(dt):
    """The observer is exact on m y'' = u with b0 = 1/m, so z2 = y'; the integral's
    rectangle rule and the held torque shift the response by O(dt) per rad of step."""
    assert _deviation(dt) < 5.0 * dt


def test_the_check_tells_another_integral_gain_apart():
    assert _deviation(1e-4, polynomial_ki_scale=2.0) > 100 * 5.0 * 1e-4


def test_the_first_torque_has_no_integral():
    """First call: z2 = 0 and the integral starts at 0: u = kp (yd - q) + kd yd'."""
    controller = AdrcController(_gains(), "pid")
    u = controller.compute(0.1, -0.2, (0.3, 0.5, 7.0, -0.6, -0.25, 9.0), 0.001)
    gains = controller.gains
    assert u == pytest.approx((gains.pid_kp[0] * 0.2 + gains.pid_kd[0] * 0.5,
                               gains.pid_kp[1] * -0.4 + gains.pid_kd[1] * -0.25), rel=1e-12)


def test_the_integral_adds_ki_e_dt_per_sample():
    controller = AdrcController(_gains(), "pid")
    first = controller.compute(0.1, -0.2, STEP, 0.001)
    controller.compute(0.1, -0.2, STEP, 0.001, applied=first)  # nothing fell short
    assert controller.state()[9:11] == pytest.approx(
        (controller.gains.pid_ki[0] * 0.9 * 0.001, controller.gains.pid_ki[1] * -0.3 * 0.001),
        rel=1e-12)


def _integral_after_saturation(tracking_time: float) -> float:
    """The hip's integral after 2 s held away from a far reference, the torque at its limit."""
    limit = 5.0
    controller = AdrcController(_gains(torque_limit=(limit, limit),
                                       pid_tracking_time=(tracking_time,) * 2), "pid")
    for _ in range(2000):
        controller.compute(0.0, 0.0, STEP, 0.001, applied=(limit, -limit))
    return controller.state()[9]


def test_while_saturated_the_integral_tracks_the_limit_instead_of_winding_up():
    """Back-calculation: I' = ki e + (u - v) / Tt = 0 where v = P + I exceeds the limit u by
    ki e Tt (P = kp e, e = 1 rad, the leg held still): I = 5 - 600 + 2000 * 0.05; with
    Tt = 1e3 s it winds up almost as ki t."""
    gains = _gains()
    assert _integral_after_saturation(0.05) == pytest.approx(
        5.0 - gains.pid_kp[0] + gains.pid_ki[0] * 0.05, rel=1e-6)
    assert _integral_after_saturation(1e3) > 0.9 * gains.pid_ki[0] * 2.0


def test_a_drive_limit_below_the_controllers_does_not_wind_the_integral_up():
    """The plant reports 2 N m applied while the controller answers up to its 5 N m: the
    integral tracks what the leg got (as with the controller's own limit at 2 N m), not
    what the controller answered."""
    def integral(controller_limit: float) -> float:
        controller = AdrcController(_gains(torque_limit=(controller_limit, 5.0),
                                           pid_tracking_time=(0.05, 0.05)), "pid")
        for _ in range(2000):
            controller.compute(0.0, 0.0, STEP, 0.001, applied=(2.0, -2.0))
        return controller.state()[9]
    assert integral(5.0) == pytest.approx(integral(2.0), rel=1e-6)
    assert integral(5.0) == pytest.approx(2.0 - _gains().pid_kp[0]
                                          + _gains().pid_ki[0] * 0.05, rel=1e-6)


def test_a_tracking_time_below_the_period_is_refused():
    with pytest.raises(ParameterError, match="^pid.tracking_time: expected >= the period"):
        AdrcController(_gains(pid_tracking_time=(0.0005, 0.07)), "pid", dt=0.001)
