"""Each law's linear part, which `exo stability` analyses, against the nonlinear law.

A linear part that drifted from its law would clear an unstable configuration, so each is
checked against the law it stands for: SM-ADRC's against the law's Jacobian on the sliding
surface (where the analysis puts the observers), ST-ADRC's secants at s = +-phi, and the
smooth laws as themselves.
"""
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from exo_controller.adrc import LIMITLESS, AdrcController, AdrcGains
from exo_controller.laws.computed_torque import ComputedTorque
from exo_controller.laws.pd_adrc import PdAdrc
from exo_controller.laws.sm_adrc import SmAdrc
from exo_controller.laws.st_adrc import StAdrc
from exo_plant.model import ExoskeletonModel

DT = 1e-3
# SM-ADRC's default K and phi, with c distinct per joint so that a hip/knee mix-up shows
SM_GAINS = AdrcGains(sm_c=(40.0, 30.0))
# References with |yd''| above K = [20, 100] and of both signs at each joint, so that
# dropping |yd''|, or its absolute value, changes the slopes
SURFACE_REFERENCES = [(0.3, -0.8, 35.0, -0.6, 1.2, -160.0),
                      (-0.2, 1.5, -45.0, -1.1, -0.4, 130.0)]
ST_W = (0.7, -1.3)  # ST-ADRC's w, hip and knee, before the sample
DISTURBANCE_ESTIMATES = (2.0, -5.0)  # z3 of hip and knee: any value, the law subtracts it
H = 1e-6  # central-difference step in z, rad or rad/s: far inside phi = [0.5, 1.0] rad/s
# Central differences on the surface are exact for sat's linear terms and O(H^2) for
# tanh's. The term c |e'| sw(s) is C1 but not C2 at e' = 0: when z2 moves by +-H, e' and s
# both move by -+H, and its difference quotient is c H / phi instead of its derivative 0
# (8e-5 at the hip). Rounding adds eps |v| / H, about 1e-9. The tolerance is twice the
# larger bound; a dropped |yd''| changes a slope by at least |yd''| / phi = 70.
JACOBIAN_TOLERANCE = 2.0 * H * max(c / phi for c, phi in zip(SM_GAINS.sm_c,
                                                            SM_GAINS.sm_boundary_layer,
                                                            strict=True))


def _observers(z):
    """Fake hip and knee observers (the laws read only z1, z2, z3) from z = (hip z, knee z)."""
    return (SimpleNamespace(z1=z[0], z2=z[1], z3=z[2]),
            SimpleNamespace(z1=z[3], z2=z[4], z3=z[5]))


def _acceleration(law, z, reference, dt=DT):
    """An ADRC law's (v_hip, v_knee) with its observers at z."""
    return law.acceleration(*_observers(z), reference, dt)


def _torque(law, q, z, reference):
    """A torque law's (u_hip, u_knee) at measured angles q with its observers at z."""
    return law.torque(*q, *_observers(z), reference, DT)


def _on_the_surface(reference):
    """Both observers at (yd, yd', z3): e = e' = 0, so s = 0, as the analysis sets them."""
    yd1, dyd1, _, yd2, dyd2, _ = reference
    return np.array([yd1, dyd1, DISTURBANCE_ESTIMATES[0], yd2, dyd2, DISTURBANCE_ESTIMATES[1]])


def _acceleration_jacobian(law, z, reference):
    """d(v_hip, v_knee) / d(hip z1, z2, z3, knee z1, z2, z3) by central differences."""
    columns = []
    for j in range(len(z)):
        step = np.zeros(len(z))
        step[j] = H
        columns.append((np.array(_acceleration(law, z + step, reference))
                        - np.array(_acceleration(law, z - step, reference))) / (2.0 * H))
    return np.column_stack(columns)


def _random_points(count=20):
    """Observer states, measured angles and references, the same on every run."""
    rng = np.random.default_rng(23)
    for _ in range(count):
        yield (rng.uniform(-2.0, 2.0, 6), tuple(rng.uniform(-1.5, 1.5, 2)),
               tuple(rng.uniform(-50.0, 50.0, 6)))


@pytest.mark.parametrize("reference", SURFACE_REFERENCES)
@pytest.mark.parametrize("switching", ["sat", "tanh"])
def test_sm_adrcs_linear_part_has_the_laws_jacobian_on_the_sliding_surface(switching,
                                                                            reference):
    """u0 = (|yd''| + K + c |e'|) sw(s) has the derivative of (|yd''| + K) s / phi where
    e = e' = 0: sw's slope there is 1 / phi, and c |e'| sw(s) is a product of two terms
    that vanish there. The linear part is affine, so its differences are exact."""
    gains = replace(SM_GAINS, sm_switching=switching)
    z = _on_the_surface(reference)
    law = _acceleration_jacobian(SmAdrc(gains, nominal=None), z, reference)
    linear = _acceleration_jacobian(SmAdrc(gains, nominal=None, linear=True), z, reference)
    np.testing.assert_allclose(linear, law, rtol=0.0, atol=JACOBIAN_TOLERANCE)


def test_sm_adrcs_sign_switching_is_analysed_as_sat():
    """sign has no derivative at s = 0: its linear part is the sat law's, at any point."""
    sign, sat = (SmAdrc(replace(SM_GAINS, sm_switching=switching), nominal=None, linear=True)
                 for switching in ("sign", "sat"))
    for z, _, reference in _random_points():
        assert (_acceleration(sign, z, reference)
                == pytest.approx(_acceleration(sat, z, reference), rel=1e-12))


def _st_at_the_layers_edge(side: float):
    """Observer states and a reference that make s = side * phi exactly at both joints
    (e = 0, e' = yd' = side * phi), with yd'' and z3 nonzero."""
    phi = AdrcGains().st_boundary_layer
    z = (0.4, 0.0, 3.0, -0.7, 0.0, -6.0)
    reference = (0.4, side * phi[0], 12.0, -0.7, side * phi[1], -25.0)
    return z, reference


def _st_laws():
    """ST-ADRC as it runs and its linear part, from the same w, default gains."""
    laws = StAdrc(AdrcGains(), nominal=None), StAdrc(AdrcGains(), nominal=None, linear=True)
    for law in laws:
        law.set_state(ST_W)
    return laws


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_st_adrcs_linear_root_term_is_the_secant_at_the_boundary_layers_edge(side):
    """k1 |s|^(1/2) sign(s) = k1 s / sqrt(phi) at s = +-phi. With dt = 0, w does not move,
    so the root term is all that differs between the two laws."""
    z, reference = _st_at_the_layers_edge(side)
    law, linear = _st_laws()
    assert (_acceleration(linear, z, reference, dt=0.0)
            == pytest.approx(_acceleration(law, z, reference, dt=0.0), rel=1e-12))


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_st_adrcs_linear_w_increment_is_the_secant_at_the_boundary_layers_edge(side):
    """k2 sign(s) dt = k2 s / phi dt at s = +-phi: both laws move w alike."""
    z, reference = _st_at_the_layers_edge(side)
    law, linear = _st_laws()
    _acceleration(law, z, reference)
    _acceleration(linear, z, reference)
    assert linear.state() == pytest.approx(law.state(), rel=1e-12)
    assert linear.state() != ST_W  # w moved: the increment was compared


@pytest.mark.parametrize("feedforward", [False, True])
def test_pd_adrc_is_its_own_linear_part(feedforward):
    """PD-ADRC replaces nothing: its linear part answers as it does, at random points."""
    gains = AdrcGains(pd_feedforward=feedforward)
    law, linear = PdAdrc(gains, nominal=None), PdAdrc(gains, nominal=None, linear=True)
    for z, _, reference in _random_points():
        assert (_acceleration(linear, z, reference)
                == pytest.approx(_acceleration(law, z, reference), rel=1e-12))


def test_computed_torque_is_its_own_linear_part():
    """Computed torque replaces nothing: its linear part answers as it does, at random
    points (it reads the measured angles too)."""
    law = ComputedTorque(AdrcGains(), ExoskeletonModel())
    linear = ComputedTorque(AdrcGains(), ExoskeletonModel(), linear=True)
    for z, q, reference in _random_points():
        assert (_torque(linear, q, z, reference)
                == pytest.approx(_torque(law, q, z, reference), rel=1e-12))


def test_pids_linear_part_is_the_pid_without_its_torque_limit():
    """The analysed copy (AdrcController.linear_part()) answers, torque and next state, as
    the PID run with no torque limit, also where the default limit would bind: the copy
    clamps nothing."""
    default_limit = AdrcGains().torque_limit
    linear, _ = AdrcController(AdrcGains(), "pid").linear_part()
    unlimited = AdrcController(replace(AdrcGains(), torque_limit=(LIMITLESS, LIMITLESS)), "pid")
    rng = np.random.default_rng(23)
    beyond_the_limit = 0
    for _ in range(20):
        # the observers' z and q2 at the last torque (7 values), then that torque and the
        # integrals, in N m
        state = (*rng.uniform(-1.0, 1.0, 7),
                 *rng.uniform(-300.0, 300.0, len(linear.state()) - 7))
        q, applied = rng.uniform(-1.0, 1.0, 2), rng.uniform(-300.0, 300.0, 2)
        reference = tuple(rng.uniform(-2.0, 2.0, 6))
        answers = []
        for controller in (linear, unlimited):
            controller.set_state(state)
            torque = controller.compute(*q, reference, DT, tuple(applied))
            answers.append((*torque, *controller.state()))
        assert answers[0] == pytest.approx(answers[1], rel=1e-12)
        beyond_the_limit += any(abs(u) > limit
                                for u, limit in zip(answers[0][:2], default_limit, strict=True))
    assert beyond_the_limit > 0
