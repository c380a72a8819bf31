"""The URDF (exo_plant.urdf) against an independent rigid-body library: pinocchio's CRBA,
RNEA and generalized gravity give the hand-written textbook M(q), C(q, q')q' and G(q)
(exo_plant.model), and its forward kinematics the frames of exo_plant.kinematics."""
import math
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio
import pytest

from exo_plant.kinematics import BASE_FRAME, frame_transforms, leg_points
from exo_plant.model import ExoskeletonModel, PlantParams
from exo_plant.urdf import robot_description
from exo_sim.patients import sample_population
from exo_sim.robot import scenario_robot_description
from exo_sim.scenario import load_scenario
from exo_trajectory.limits import JointLimits

LIMITS = JointLimits((-0.5, -1.9), (2.0, 0.1), (6.0, 8.0))
EFFORT = (120.0, 80.0)
STATES = 100
TOLERANCE = 1e-9


def _legs():
    """Table I and two patients of the sampler (their own lengths, masses, inertias)."""
    patients = sample_population(2, seed=3)
    return [PlantParams()] + [patient.leg.plant for patient in patients]


@pytest.fixture(params=range(3), ids=["table_I", "patient_0", "patient_1"])
def leg(request):
    params = _legs()[request.param]
    model = pinocchio.buildModelFromXML(robot_description(params, LIMITS, EFFORT))
    model.gravity.linear = np.array([0.0, 0.0, -params.g])
    return params, model, model.createData()


def _states(seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(STATES):
        yield rng.uniform(-math.pi, math.pi, 2), rng.uniform(-10.0, 10.0, 2)


def test_mass_matrix_is_pinocchios_crba(leg):
    params, model, data = leg
    ours = ExoskeletonModel(params)
    for q, _dq in _states(1):
        crba = pinocchio.crba(model, data, q)
        crba = np.triu(crba) + np.triu(crba, 1).T  # pinocchio fills the upper triangle
        np.testing.assert_allclose(ours.mass_matrix(q), crba, rtol=TOLERANCE,
                                   atol=TOLERANCE)


def test_coriolis_times_velocity_is_pinocchios_rnea_without_gravity(leg):
    params, model, data = leg
    ours = ExoskeletonModel(params)
    for q, dq in _states(2):
        bias = pinocchio.rnea(model, data, q, dq, np.zeros(2))  # C q' + G
        gravity = pinocchio.computeGeneralizedGravity(model, data, q)
        np.testing.assert_allclose(ours.coriolis_matrix(q, dq) @ dq, bias - gravity,
                                   rtol=TOLERANCE, atol=TOLERANCE)


def test_gravity_is_pinocchios_generalized_gravity(leg):
    params, model, data = leg
    ours = ExoskeletonModel(params)
    for q, _dq in _states(3):
        np.testing.assert_allclose(ours.gravity(q),
                                   pinocchio.computeGeneralizedGravity(model, data, q),
                                   rtol=TOLERANCE, atol=TOLERANCE)


def test_knee_and_foot_are_where_pinocchio_puts_the_shank_and_foot_frames(leg):
    params, model, data = leg
    for q, _dq in _states(4):
        pinocchio.framesForwardKinematics(model, data, q)
        knee_x, knee_z, foot_x, foot_z = leg_points(params.L1, params.L2, *q)
        for frame, (x, z) in (("shank", (knee_x, knee_z)), ("foot", (foot_x, foot_z))):
            placement = data.oMf[model.getFrameId(frame)]
            np.testing.assert_allclose(placement.translation, (x, 0.0, z), atol=1e-12)


def test_frame_transforms_compose_to_pinocchios_placements(leg):
    params, model, data = leg
    for q, _dq in _states(5):
        pinocchio.framesForwardKinematics(model, data, q)
        placement = pinocchio.SE3.Identity()
        for transform in frame_transforms(params.L1, params.L2, *q):
            x, y, z, w = transform.rotation
            step = pinocchio.SE3(pinocchio.Quaternion(w, x, y, z).matrix(),
                                 np.array(transform.translation))
            placement = placement * step
            expected = data.oMf[model.getFrameId(transform.child)]
            np.testing.assert_allclose(placement.homogeneous, expected.homogeneous,
                                       atol=1e-12)


def test_hip_flexion_swings_the_foot_forward():
    # the stated convention: positive hip angle moves the foot to +x (forward)
    _knee_x, _knee_z, foot_x, foot_z = leg_points(0.54, 0.48, 0.3, 0.0)
    assert foot_x > 0.0 and foot_z < 0.0
    _knee_x, _knee_z, foot_x, _foot_z = leg_points(0.54, 0.48, 0.0, -0.5)
    assert foot_x < 0.0  # knee flexion folds the shank back


def test_limits_come_from_the_range_of_motion_table_and_the_torque_limit():
    robot = ET.fromstring(robot_description(PlantParams(), LIMITS, EFFORT))
    joints = {joint.get("name"): joint for joint in robot.iter("joint")}
    assert sorted(joints) == ["ankle", "hip", "knee"]
    for index, name in enumerate(("hip", "knee")):
        limit = joints[name].find("limit")
        assert float(limit.get("lower")) == LIMITS.position_min[index]
        assert float(limit.get("upper")) == LIMITS.position_max[index]
        assert float(limit.get("velocity")) == LIMITS.velocity_max[index]
        assert float(limit.get("effort")) == EFFORT[index]
    assert robot.find("link").get("name") == BASE_FRAME


def test_a_patients_parameter_file_changes_the_scenarios_urdf(tmp_path):
    params = tmp_path / "patient.yaml"
    params.write_text("exo_plant:\n  ros__parameters:\n    model.L1: 0.47\n    model.m1: 6.5\n")
    default = scenario_robot_description(load_scenario("paper_nominal"))
    patient = scenario_robot_description(load_scenario("paper_nominal", params_files=(params,)))
    knee = ET.fromstring(patient).find("joint[@name='knee']/origin")
    assert knee.get("xyz") == "0.0 0.0 -0.47"
    thigh_mass = ET.fromstring(patient).find("link[@name='thigh']/inertial/mass")
    assert thigh_mass.get("value") == "6.5"
    assert default != patient and "patient.yaml" in patient


def test_the_paper_variant_says_its_urdf_is_the_textbook_leg():
    text = robot_description(PlantParams(variant="paper"), LIMITS, EFFORT)
    assert "no rigid body" in text
    assert "no rigid body" not in robot_description(PlantParams(), LIMITS, EFFORT)


def test_a_file_name_with_dashes_keeps_the_urdf_well_formed():
    text = robot_description(PlantParams(), LIMITS, EFFORT, comment="from my---patient--x.yaml")
    assert ET.fromstring(text).get("name") == "exo_leg"
    assert "--" not in text.split("<!--", 1)[1].split("-->", 1)[0]
