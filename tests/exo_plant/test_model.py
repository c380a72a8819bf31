"""The leg's dynamics, Eq. 1-6: structure, the printed formulas, energy."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exo_common.params import ParameterError
from exo_plant.model import ExoskeletonModel, PlantParams
from exo_plant.simulator import PlantSimulator

GRID = [(q1, q2) for q1 in np.linspace(-math.pi, math.pi, 9)
        for q2 in np.linspace(-math.pi, math.pi, 13)]


def test_mass_matrix_is_symmetric_positive_definite_over_a_grid(model):
    for q in GRID:
        m = model.mass_matrix(q)
        assert m[0, 1] == m[1, 0]
        assert np.all(np.linalg.eigvalsh(m) > 0.0), q


def _mass_matrix_rate(model, q, dq, h=1e-6):
    """dM/dt = dM/dq2 * q2' by central differences (M depends on q2 only)."""
    up = model.mass_matrix((q[0], q[1] + h))
    down = model.mass_matrix((q[0], q[1] - h))
    return (up - down) / (2 * h) * dq[1]


def test_textbook_mdot_minus_2c_is_skew_symmetric(textbook):
    rng = np.random.default_rng(1)
    for _ in range(50):
        q, dq = rng.uniform(-3, 3, 2), rng.uniform(-10, 10, 2)
        n = _mass_matrix_rate(textbook, q, dq) - 2 * textbook.coriolis_matrix(q, dq)
        np.testing.assert_allclose(n + n.T, 0.0, atol=1e-7)


def test_paper_variant_is_not_skew_symmetric_because_of_the_m11_typo():
    paper = ExoskeletonModel(PlantParams(variant="paper"))
    q, dq = (0.3, 0.7), (1.0, 2.0)
    n = _mass_matrix_rate(paper, q, dq) - 2 * paper.coriolis_matrix(q, dq)
    assert abs(n[0, 0]) > 0.1


def test_textbook_energy_is_conserved_without_input_or_disturbance(textbook):
    sim = PlantSimulator(textbook, dt=0.001)
    sim.reset((1.0, -0.5), (0.5, -1.0))
    start = textbook.total_energy((sim.q1, sim.q2), (sim.dq1, sim.dq2))
    worst = 0.0
    for _ in range(5000):
        sim.step(0.0, 0.0)
        energy = textbook.total_energy((sim.q1, sim.q2), (sim.dq1, sim.dq2))
        worst = max(worst, abs(energy - start) / abs(start))
    assert worst < 1e-6


def test_textbook_gravity_is_the_gradient_of_potential_energy(textbook):
    h = 1e-6
    for q1, q2 in GRID:
        grad = [(textbook.potential_energy((q1 + h, q2)) - textbook.potential_energy((q1 - h, q2)))
                / (2 * h),
                (textbook.potential_energy((q1, q2 + h)) - textbook.potential_energy((q1, q2 - h)))
                / (2 * h)]
        np.testing.assert_allclose(textbook.gravity((q1, q2)), grad, atol=1e-6)


@pytest.mark.parametrize("q1, q2, dq1, dq2", [(0.0, 0.0, 0.0, 0.0), (0.5, -1.2, 2.0, -3.0),
                                              (-2.0, 2.5, -1.0, 4.0)])
def test_paper_variant_equals_the_printed_formulas(q1, q2, dq1, dq2):
    """Eq. 3-5 typed in again from the paper, with Table I."""
    L1, r1, r2, m1, m2, I1, I2, g = 0.54, 0.2338, 0.241, 8.0, 3.72, 0.42, 0.07, 9.8
    M11 = I1 + I2 + m1 * r1**2 + m2 * L1**2 + m2 * r2**2 + 2 * m2 * r1 * r2 * math.cos(q2)
    M12 = I2 + m2 * r2**2 + m2 * L1 * r2 * math.cos(q2)
    M22 = I2 + m2 * r2**2
    C = [[-m2 * L1 * r2 * math.sin(q2) * dq2, -m2 * L1 * r2 * math.sin(q2) * (dq1 + dq2)],
         [m2 * L1 * r2 * math.sin(q2) * dq1, 0.0]]
    G = [m1 * r1 * g * math.sin(q1) + m2 * g * L1 * math.sin(q1) + m2 * g * r2 * math.sin(q1 + q2),
         m2 * g * r2 * math.cos(q1 + q2)]
    paper = ExoskeletonModel(PlantParams(variant="paper"))
    np.testing.assert_allclose(paper.mass_matrix((q1, q2)), [[M11, M12], [M12, M22]], rtol=1e-14)
    np.testing.assert_allclose(paper.coriolis_matrix((q1, q2), (dq1, dq2)), C, atol=1e-14)
    np.testing.assert_allclose(paper.gravity((q1, q2)), G, atol=1e-13)


def test_forward_dynamics_solves_equation_1(model):
    q, dq, u, d = np.array([0.4, -0.9]), np.array([1.5, -2.5]), np.array([30.0, -4.0]), \
        np.array([0.5, 0.2])
    ddq = model.forward_dynamics(q, dq, u, d)
    lhs = model.mass_matrix(q) @ ddq + model.coriolis_matrix(q, dq) @ dq + model.gravity(q) + d
    np.testing.assert_allclose(lhs, u, atol=1e-12)


def test_plant_params_refuse_a_non_physical_value_by_name():
    with pytest.raises(ParameterError, match="model.m2"):
        PlantParams(m2=-1.0)


def test_plant_params_from_dict_refuses_unknown_names_and_lists_the_known():
    with pytest.raises(ParameterError, match="^mass: unknown model parameter; known: I1, I2, "
                                             "L1, L2, g, m1, m2, r1, r2, variant$"):
        PlantParams.from_dict({"mass": 3.0})


def test_plant_params_from_yaml_refuses_a_file_that_is_not_a_mapping(tmp_path):
    path = tmp_path / "leg.yaml"
    path.write_text("- 3.72\n- 0.241\n")
    with pytest.raises(ParameterError, match=f"^{path}: expected a mapping of model parameters$"):
        PlantParams.from_yaml(str(path))


def test_plant_params_from_yaml_keeps_table_1_defaults(tmp_path):
    path = tmp_path / "leg.yaml"
    path.write_text("m2: 4.0\nvariant: textbook\n")
    params = PlantParams.from_yaml(str(path))
    assert (params.m2, params.variant, params.L1) == (4.0, "textbook", 0.54)

def test_the_potential_energy_is_zero_hanging_straight_down(textbook):
    assert textbook.potential_energy((0.0, 0.0)) == 0.0


_ANGLE = st.floats(-math.pi, math.pi)
_RATE = st.floats(-10.0, 10.0)
_PHYSICAL = st.builds(PlantParams, L1=st.floats(0.1, 2.0), L2=st.floats(0.1, 2.0),
                      r1=st.floats(0.01, 1.0), r2=st.floats(0.01, 1.0),
                      m1=st.floats(0.1, 100.0), m2=st.floats(0.1, 100.0),
                      I1=st.floats(0.001, 10.0), I2=st.floats(0.001, 10.0),
                      variant=st.just("textbook"))


@given(_PHYSICAL, _ANGLE, _ANGLE)
def test_any_physical_legs_mass_matrix_is_symmetric_positive_definite(params, q1, q2):
    """Kinetic energy is positive for every motion of any leg the textbook model describes."""
    m = ExoskeletonModel(params).mass_matrix((q1, q2))
    assert m[0, 1] == m[1, 0]
    assert m[0, 0] > 0.0 and np.linalg.det(m) > 0.0


@given(st.sampled_from(["paper", "textbook"]), _ANGLE, _ANGLE, _RATE, _RATE,
       st.floats(-100.0, 100.0), st.floats(-100.0, 100.0), st.floats(-10.0, 10.0),
       st.floats(-10.0, 10.0))
def test_forward_dynamics_solves_equation_1_anywhere(variant, q1, q2, dq1, dq2, u1, u2, d1, d2):
    model = ExoskeletonModel(PlantParams(variant=variant))
    q, dq, u, d = np.array([q1, q2]), np.array([dq1, dq2]), np.array([u1, u2]), np.array([d1, d2])
    ddq = model.forward_dynamics(q, dq, u, d)
    lhs = model.mass_matrix(q) @ ddq + model.coriolis_matrix(q, dq) @ dq + model.gravity(q) + d
    np.testing.assert_allclose(lhs, u, rtol=1e-9, atol=1e-9)


@settings(max_examples=20)
@given(_ANGLE, _ANGLE, st.floats(-3.0, 3.0), st.floats(-3.0, 3.0))
def test_the_textbook_leg_conserves_energy_from_any_start(q1, q2, dq1, dq2):
    """Free swinging for 1 s, RK4 at 1 ms: energy drifts by less than 1e-7 of its scale."""
    textbook = ExoskeletonModel(PlantParams(variant="textbook"))
    sim = PlantSimulator(textbook, dt=0.001)
    sim.reset((q1, q2), (dq1, dq2))
    start = textbook.total_energy((q1, q2), (dq1, dq2))
    scale = start + 1.0  # J; energy is >= 0, and a leg nearly at rest has nearly none
    for _ in range(10):
        for _ in range(100):
            sim.step(0.0, 0.0)
        energy = textbook.total_energy((sim.q1, sim.q2), (sim.dq1, sim.dq2))
        assert abs(energy - start) < 1e-7 * scale
