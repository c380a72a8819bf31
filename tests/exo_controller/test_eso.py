"""The extended state observer: convergence, discrete poles, limit dt -> 0."""
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from exo_controller.eso import DiscreteESO


def _double_integrator(y, dy, f, v, dt):
    """Exact ZOH step of y'' = f + v with f and v constant over the step."""
    return y + dt * dy + 0.5 * dt * dt * (f + v), dy + dt * (f + v)


@pytest.mark.parametrize("method", ["zoh", "euler"])
def test_eso_converges_on_a_double_integrator_with_unknown_constant_f(method):
    dt, f = 0.001, 3.0
    eso = DiscreteESO(50.0, method)
    y, dy = 0.2, 0.0
    eso.reset(y)
    for k in range(1000):  # w0 t = 50: the transient has died out
        v = math.sin(5.0 * k * dt)
        y, dy = _double_integrator(y, dy, f, v, dt)
        eso.update(y, v, dt)
    # zoh is exact for a held input; euler lags one sample and is O(dt) off
    tolerance = 1e-6 if method == "zoh" else 1e-3
    assert eso.z3 == pytest.approx(f, abs=tolerance)
    assert eso.z2 == pytest.approx(dy, abs=tolerance * 10)


def _zoh_error_matrix(eso, dt):
    """e(k) = (I - Lc C) Phi e(k-1)."""
    l1, l2, l3 = eso.gains(dt)
    phi = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    gain = np.array([[l1], [l2], [l3]])
    c = np.array([[1.0, 0.0, 0.0]])
    return (np.eye(3) - gain @ c) @ phi


@pytest.mark.parametrize("dt", [1e-3, 2e-4])
def test_zoh_observer_places_all_three_poles_at_exp_minus_w0_dt(dt):
    eso = DiscreteESO(98.0, "zoh")
    beta = math.exp(-98.0 * dt)
    np.testing.assert_allclose(np.poly(_zoh_error_matrix(eso, dt)), np.poly([beta] * 3),
                               atol=1e-12)


def test_euler_observer_places_all_three_poles_at_1_minus_w0_dt():
    dt = 1e-3
    eso = DiscreteESO(98.0, "euler")
    l1, l2, l3 = eso.gains(dt)
    matrix = np.eye(3) + dt * np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]) \
        - np.array([[l1], [l2], [l3]]) @ np.array([[1.0, 0.0, 0.0]])
    np.testing.assert_allclose(np.poly(matrix), np.poly([1.0 - 98.0 * dt] * 3), atol=1e-12)


def _continuous_observer(w0, signal, t_end, h=1e-5):
    """RK4 of z' = A z + L (y(t) - z1) with v = 0, started at z = (y(0), 0, 0)."""
    gains = np.array([3 * w0, 3 * w0 ** 2, w0 ** 3])
    z = np.array([signal(0.0), 0.0, 0.0])

    def rate(t, z):
        return np.array([z[1], z[2], 0.0]) + gains * (signal(t) - z[0])

    t = 0.0
    for _ in range(int(round(t_end / h))):
        k1 = rate(t, z)
        k2 = rate(t + h / 2, z + h / 2 * k1)
        k3 = rate(t + h / 2, z + h / 2 * k2)
        k4 = rate(t + h, z + h * k3)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += h
    return z


@pytest.mark.parametrize("method", ["zoh", "euler"])
def test_discrete_observer_approaches_the_continuous_one_as_dt_shrinks(method):
    w0, t_end = 40.0, 0.3

    def signal(t):  # y'' = f with f = 1 - 9 sin(3t), v = 0
        return math.sin(3 * t) + 0.5 * t * t

    reference = _continuous_observer(w0, signal, t_end)
    errors = []
    for dt in (1e-3, 1e-4):
        eso = DiscreteESO(w0, method)
        eso.reset(signal(0.0))
        for k in range(1, int(round(t_end / dt)) + 1):
            eso.update(signal(k * dt), 0.0, dt)
        errors.append(np.abs(np.array([eso.z1, eso.z2, eso.z3]) - reference) / (1 + abs(reference)))
    assert np.all(errors[1] < errors[0] / 5)   # first order in dt
    assert np.all(errors[1] < 2e-2)


@pytest.mark.parametrize("bandwidth", [0.0, -1.0, math.inf, math.nan])
def test_eso_refuses_a_bandwidth_that_is_not_a_positive_number(bandwidth):
    with pytest.raises(ValueError, match="^eso.bandwidth: expected a number > 0, got "):
        DiscreteESO(bandwidth, "zoh")
    eso = DiscreteESO(98.0, "zoh")
    with pytest.raises(ValueError, match="^eso.bandwidth: expected a number > 0, got "):
        eso.retune(bandwidth)
    assert eso.bandwidth == 98.0


def test_any_positive_bandwidth_is_accepted():
    eso = DiscreteESO(0.5, "zoh")
    eso.retune(0.25)
    assert eso.bandwidth == 0.25


def test_eso_refuses_an_unknown_discretization_naming_the_choices():
    with pytest.raises(ValueError, match="^eso.discretization: expected one of zoh, euler, "
                                         "got 'rk4'$"):
        DiscreteESO(98.0, "rk4")


_HELD_INPUTS = st.lists(st.floats(-50.0, 50.0), min_size=1, max_size=50)


@given(st.floats(-1.0, 1.0), st.floats(-5.0, 5.0), st.floats(-20.0, 20.0), _HELD_INPUTS,
       st.floats(1.0, 500.0), st.sampled_from([1e-4, 1e-3, 1e-2]))
def test_the_zoh_observer_started_on_the_true_state_stays_on_it(y, dy, f, inputs, w0, dt):
    """For y'' = f + v with f constant and v held over each period, the ZOH prediction is
    the exact discretisation: the innovation stays zero and z stays (y, y', f)."""
    eso = DiscreteESO(w0, "zoh")
    eso.reset(y, dy, f)
    for v in inputs:
        y, dy = _double_integrator(y, dy, f, v, dt)
        eso.update(y, v, dt)
        assert (eso.z1, eso.z2, eso.z3) == pytest.approx((y, dy, f), rel=1e-9, abs=1e-9)
