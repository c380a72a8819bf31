"""ST-ADRC: finite-time convergence of s, a continuous torque, the law's own equations."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from exo_controller.adrc import AdrcController, AdrcGains
from exo_controller.laws.st_adrc import StAdrc
from tests.exo_controller.closed_loop import on_double_integrators, sine_reference

B = (2.0, 0.5)
C, K1, K2 = (5.0, 5.0), (3.0, 3.0), (5.0, 5.0)


def _run(law: str, dt: float, duration: float = 2.5):
    """s = e' + c e (exact: on y'' = b0 u the observer is) and the torque, per sample."""
    gains = AdrcGains(b0_mode="scalar", b0=B, st_c=C, st_k1=K1, st_k2=K2, sm_c=C, sm_K=K1,
                      sm_switching="sign", torque_limit=(1e6, 1e6))
    t, y, dy, u = on_double_integrators(AdrcController(gains, law), B, dt,
                                        int(round(duration / dt)), y0=(0.2, -0.3))
    reference = np.array([sine_reference(x) for x in t])
    s = reference[:, [1, 4]] - dy + np.array(C) * (reference[:, [0, 3]] - y)
    return t, s, u


def _settling_time(t, s, band: float) -> float:
    """The time from which |s| <= band to the end (inf if it never settles)."""
    outside = np.nonzero(np.abs(s) > band)[0]
    return t[outside[-1] + 1] if outside.size and outside[-1] + 1 < len(t) else (
        t[0] if not outside.size else math.inf)


@pytest.mark.parametrize("joint", [0, 1])
def test_s_reaches_its_sampling_band_in_a_finite_time_that_does_not_depend_on_dt(joint):
    """Without perturbation any k1, k2 > 0 converge in finite time (Moreno & Osorio 2012);
    sampled, s then stays within (k1 dt)^2 (Levant 2003). An exponential convergence would
    need ln(100) / rate longer to reach the band 100 times narrower at dt / 10."""
    settled = []
    for dt in (1e-3, 1e-4):
        t, s, _ = _run("st_adrc", dt)
        assert abs(s[0, joint]) > 0.05
        settled.append(_settling_time(t, s[:, joint], (K1[joint] * dt) ** 2))
    assert settled[0] < 2.0
    assert settled[1] == pytest.approx(settled[0], rel=0.05)


def test_the_torque_is_continuous_its_steps_shrink_with_dt():
    """Once converged the torque moves by O(dt) per sample; SM-ADRC's sign switches it
    between levels whatever dt is."""
    def largest_step(law, dt):
        t, _, u = _run(law, dt)
        return np.max(np.abs(np.diff(u[t > 2.0], axis=0)))
    assert largest_step("st_adrc", 1e-4) < 0.2 * largest_step("st_adrc", 1e-3)
    assert largest_step("sm_adrc", 1e-4) > 0.5 * largest_step("sm_adrc", 1e-3)


def test_the_first_torque_is_the_law_at_the_measured_position():
    """First call: z = (q, 0, 0), w = 0: s = yd' + c (yd - q),
    u0 = yd'' + c yd' + k1 |s|^(1/2) sign(s); u = u0 / b0. The knee's s is negative."""
    gains = AdrcGains(b0_mode="scalar", b0=(0.5, 2.0), st_c=(2.0, 0.5), st_k1=(3.0, 4.0),
                      st_k2=(7.0, 9.0))
    controller = AdrcController(gains, "st_adrc")
    u = controller.compute(0.1, -0.2, (0.3, 0.5, 7.0, -0.6, -0.25, 9.0), 0.001)
    s1, s2 = 0.5 + 2.0 * 0.2, -0.25 + 0.5 * -0.4
    assert u == pytest.approx(((7.0 + 2.0 * 0.5 + 3.0 * math.sqrt(s1)) / 0.5,
                               (9.0 + 0.5 * -0.25 - 4.0 * math.sqrt(-s2)) / 2.0), rel=1e-12)
    assert controller.state()[9:11] == (0.0, 0.0)  # w integrates nothing at the first sample


def test_w_integrates_k2_sign_s_over_each_period():
    gains = AdrcGains(st_k2=(7.0, 9.0))
    controller = AdrcController(gains, "st_adrc")
    reference = (0.3, 0.0, 0.0, -0.6, 0.0, 0.0)  # s > 0 at the hip, < 0 at the knee
    controller.compute(0.1, -0.2, reference, 0.001)
    controller.compute(0.1, -0.2, reference, 0.002, applied=(0.0, 0.0))
    assert controller.state()[9:11] == pytest.approx((7.0 * 0.002, -9.0 * 0.002), rel=1e-12)


def test_its_linear_part_takes_the_secant_slopes_over_the_boundary_layer():
    """k1 |s|^(1/2) sign(s) -> k1 s / sqrt(phi), k2 sign(s) -> k2 s / phi."""
    gains = AdrcGains(st_c=(2.0, 2.0), st_k1=(3.0, 3.0), st_k2=(8.0, 8.0),
                      st_boundary_layer=(0.04, 0.25))
    law = StAdrc(gains, nominal=None, linear=True)
    law.set_state((0.5, -0.5))
    hip, knee = SimpleNamespace(z1=0.0, z2=0.0, z3=1.0), SimpleNamespace(z1=0.0, z2=0.0, z3=0.0)
    dt = 0.001
    v = law.acceleration(hip, knee, (0.0, 0.1, 0.0, 0.0, -0.1, 0.0), dt)  # s = e' = yd'
    w = (0.5 + dt * 8.0 * 0.1 / 0.04, -0.5 + dt * 8.0 * -0.1 / 0.25)
    assert law.state() == pytest.approx(w, rel=1e-12)
    assert v == pytest.approx((2.0 * 0.1 + 3.0 * 0.1 / 0.2 + w[0] - 1.0,
                               2.0 * -0.1 + 3.0 * -0.1 / 0.5 + w[1]), rel=1e-12)


def test_its_linear_part_is_said_in_words():
    gains = AdrcGains(st_boundary_layer=(0.04, 0.25))
    _, what = AdrcController(gains, "st_adrc").linear_part()
    assert what == ("st_adrc without torque limit; k1 |s|^(1/2) sign(s) analysed as "
                    "k1 s / sqrt(phi) and k2 sign(s) as k2 s / phi with phi = [0.04, 0.25] "
                    "(secant slopes over the boundary layer, the equivalent linear part)")


def test_held_at_the_torque_limit_w_does_not_wind_up():
    """The leg held 1 rad from the reference for 2 s with the torque at its limit: without
    anti-windup w grows as k2 t (66 / 176 rad/s^2 with the defaults); held, it stops where
    it was once the clamp cuts the answer for good (here within the first second)."""
    gains = AdrcGains(torque_limit=(5.0, 5.0))
    controller = AdrcController(gains, "st_adrc")
    far = (1.0, 0.0, 0.0, -1.0, 0.0, 0.0)
    w = []
    for k in range(2000):
        answer = controller.compute(0.0, 0.0, far, 0.001)
        if k in (999, 1999):
            w.append(controller.state()[9:11])
    assert answer == (5.0, -5.0)
    assert w[1] == w[0]
    assert all(abs(x) < 0.5 * k2 * 2.0 for x, k2 in zip(w[1], gains.st_k2, strict=True))


def test_w_integrates_on_when_the_clamp_cut_the_other_way():
    """Conditional integration holds w only while integrating would push further into
    the limit: with s > 0 and the answer cut from below, w integrates."""
    law = StAdrc(AdrcGains(st_k2=(7.0, 9.0)), nominal=None)
    hip, knee = SimpleNamespace(z1=0.0, z2=0.0, z3=0.0), SimpleNamespace(z1=0.0, z2=0.0, z3=0.0)
    reference = (0.3, 0.0, 0.0, -0.6, 0.0, 0.0)  # s > 0 at the hip, < 0 at the knee
    law.acceleration(hip, knee, reference, 0.001, clipped=(1.0, -1.0))
    assert law.state() == pytest.approx((7.0 * 0.001, -9.0 * 0.001), rel=1e-12)
    law.acceleration(hip, knee, reference, 0.001, clipped=(-1.0, 1.0))  # cut the same way
    assert law.state() == pytest.approx((7.0 * 0.001, -9.0 * 0.001), rel=1e-12)
