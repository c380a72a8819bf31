"""The offline engine and scenario loading."""
import math

import numpy as np
import pytest

from exo_controller.adrc import BUMPLESS_STEP
from exo_sim.offline import Switch, initial_state, run_offline
from exo_sim.scenario import ScenarioError, load_scenario, read_parameter_file


@pytest.fixture(scope="module")
def nominal():
    return load_scenario("paper_nominal")


def test_a_run_is_deterministic(nominal):
    first = run_offline(nominal, "sm_adrc", duration=1.0)
    second = run_offline(nominal, "sm_adrc", duration=1.0)
    assert first.joints == second.joints


def test_the_plant_starts_on_the_reference_at_rest(nominal):
    profile = nominal.trajectory.make_profile()
    position, velocity = initial_state(nominal, profile)
    reference = profile.sample(0.0)
    assert position == (reference[0], reference[3]) and velocity == (0.0, 0.0)


def test_the_hip_disturbance_changes_hip_tracking_only_after_2_s():
    nominal = run_offline(load_scenario("paper_nominal"), "pd_adrc", duration=2.0)
    disturbed = run_offline(load_scenario("paper_hip_disturbance"), "pd_adrc", duration=2.0)
    assert disturbed.joints == nominal.joints
    nominal = run_offline(load_scenario("paper_nominal"), "pd_adrc", duration=3.0)
    disturbed = run_offline(load_scenario("paper_hip_disturbance"), "pd_adrc", duration=3.0)
    assert disturbed.joints["hip"]["iau"] != nominal.joints["hip"]["iau"]


def test_a_switch_acts_at_its_time_and_reports_the_torque_step(nominal):
    plain = run_offline(nominal, "pd_adrc", duration=1.0)
    switched = run_offline(nominal, "pd_adrc", duration=1.0,
                           switches=(Switch.parse("0.5=sm_adrc"),))
    (entry,) = switched.switches
    assert entry["time"] == 0.5 and entry["to"] == "sm_adrc"
    assert set(entry["torque_step"]) == {"hip", "knee"}
    assert switched.joints != plain.joints


def _switch_step(law, blend_time=None, scenario="stride_nominal"):
    overrides = ({"exo_controller": {"switch.blend_time": blend_time}}
                 if blend_time is not None else None)
    (entry,) = run_offline(load_scenario(scenario, overrides), "pd_adrc", duration=1.2,
                           switches=(Switch(1.0, law),)).switches
    return np.array([entry["torque_step"]["hip"], entry["torque_step"]["knee"]])


def _jump(law: str, scenario: str = "stride_nominal") -> np.ndarray:
    """The jump between the laws at the switch: over the longest blend (10 s) the switch's
    own step is dt / T of it, far within the bumpless bound."""
    return _switch_step(law, 10.0, scenario) / (0.001 / 10.0)


@pytest.mark.parametrize("law", ["sm_adrc", "st_adrc", "computed_torque", "pid"])
def test_a_blended_switch_steps_dt_over_t_of_the_jump_between_the_laws(law):
    """Up to the switch both runs are one; at its sample the handover (switch.blend_time
    0.1 s) answers 1 % of the way from the old law's torque to the new law's, or
    BUMPLESS_STEP where 1 % is more."""
    jump, blended = _jump(law), _switch_step(law)
    assert np.abs(jump).max() > 0.1  # the laws differ there
    expected = np.sign(jump) * np.minimum(0.01 * np.abs(jump), BUMPLESS_STEP)
    np.testing.assert_allclose(blended, expected, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("blend_time", [None, 0.0])
def test_a_switchs_own_torque_step_stays_within_5_n_m_where_the_jump_is_far_beyond(
        blend_time):
    """The paper-matching configuration's PD-ADRC and its bang-bang SM-ADRC differ by
    about 25 N m at this switch; its own step is within the 5 N m bound, with the
    default blend and without one."""
    assert np.abs(_jump("sm_adrc", "paper_match_nominal")).max() > 20.0
    step = _switch_step("sm_adrc", blend_time, "paper_match_nominal")
    assert np.abs(step).max() == pytest.approx(BUMPLESS_STEP, rel=1e-9) if blend_time == 0.0 \
        else np.abs(step).max() <= BUMPLESS_STEP


def test_a_switch_during_a_blend_goes_on_from_where_the_blend_was():
    """Switched again 50 ms into a blend: the torque moves on smoothly from the blend's
    answer (it used to jump by the rest of the first blend: 6.6 N m here)."""
    result = run_offline(load_scenario("stride_nominal"), "pd_adrc", duration=1.4,
                         switches=(Switch(1.0, "pid"), Switch(1.05, "sm_adrc")), trace=True)
    single = run_offline(load_scenario("stride_nominal"), "pd_adrc", duration=1.4,
                         switches=(Switch(1.0, "pid"),), trace=True)
    window = slice(900, 1300)
    steady = np.abs(np.diff(single.torques[window], axis=0)).max()
    assert np.abs(np.diff(result.torques[window], axis=0)).max() < 2.0 * steady + 0.1
    assert all(max(abs(v) for v in e["torque_step"].values()) <= 5.0
               for e in result.switches)


@pytest.mark.parametrize("text", ["0=sm_adrc", "0.0=pd_adrc", "0.5=sm_adrc", "9=sm_adrc"])
def test_a_switch_at_the_start_or_after_the_end_is_refused(nominal, text):
    with pytest.raises(ValueError, match="--switch"):
        run_offline(nominal, "pd_adrc", duration=0.5, switches=(Switch.parse(text),))


def test_of_two_switches_on_one_sample_the_last_given_wins(nominal):
    both = run_offline(nominal, "pd_adrc", duration=0.6,
                       switches=(Switch.parse("0.3=sm_adrc"), Switch.parse("0.3=pd_adrc")))
    assert [entry["to"] for entry in both.switches] == ["sm_adrc", "pd_adrc"]
    assert both.joints == run_offline(nominal, "pd_adrc", duration=0.6).joints


def test_samples_and_duration_follow_dt(nominal):
    result = run_offline(nominal, "pd_adrc", duration=0.25)
    assert result.samples == 250 and result.duration == pytest.approx(0.25)


@pytest.mark.parametrize("duration", [0.0, -1.0, math.nan])
def test_a_bad_duration_is_refused(nominal, duration):
    with pytest.raises(ValueError, match="--duration"):
        run_offline(nominal, "pd_adrc", duration=duration)


def test_later_files_and_overrides_win(nominal):
    assert nominal.controller.gains.kp == (1600.0, 1600.0)
    tuned = load_scenario("paper_nominal", overrides={"exo_controller": {"pd.kp": [100.0, 200.0]}})
    assert tuned.controller.gains.kp == (100.0, 200.0)
    disturbed = load_scenario("paper_knee_disturbance")
    assert (disturbed.plant.disturbance.type, disturbed.plant.disturbance.joint) == \
        ("step_torque", "knee")


def test_the_wildcard_section_reaches_every_node_that_has_the_parameter(nominal):
    assert nominal.plant.dt == nominal.controller.dt == nominal.metrics["dt"] == 0.001


def test_a_parameter_file_flattens_nested_keys(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("/exo_controller:\n  ros__parameters:\n    sm: {K: [1.0, 2.0]}\n")
    assert read_parameter_file(path) == {"exo_controller": {"sm.K": [1.0, 2.0]}}


def test_a_parameter_file_without_ros__parameters_is_refused(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("exo_plant:\n  substeps: 2\n")
    with pytest.raises(ScenarioError, match="ros__parameters"):
        read_parameter_file(path)


def test_paper_scenarios_do_not_saturate_the_torque():
    for name in ("paper_nominal", "paper_hip_disturbance", "paper_knee_disturbance"):
        for law in ("pd_adrc", "sm_adrc"):
            assert run_offline(load_scenario(name), law).saturated_ticks == [0, 0], (name, law)


def test_the_metrics_see_the_measured_positions_as_the_metrics_node_does():
    """With a coarse encoder, y = yd - e of every traced sample is a whole count."""
    count = 2.0 * math.pi / 4096
    scenario = load_scenario("paper_nominal", {"exo_plant": {
        "encoder.counts_per_revolution": 4096}})
    result = run_offline(scenario, "pd_adrc", duration=0.3, trace=True)
    reference = scenario.trajectory.make_profile().sample_many(
        np.arange(result.samples) * scenario.plant.dt)
    measured = reference[:, [0, 3]] - result.errors
    assert abs(measured / count - (measured / count).round()).max() < 1e-6


def test_the_metrics_see_the_applied_torque_as_the_metrics_node_does():
    """An actuator limited to 1 N m: the torque integral is at most 1 N m x the duration,
    while the controller commands far more."""
    scenario = load_scenario("paper_nominal", {"exo_plant": {
        "actuator.torque_limit": [1.0, 1.0]}})
    limited = run_offline(scenario, "pd_adrc", duration=0.5)
    for joint in ("hip", "knee"):
        assert limited.joints[joint]["iau"] <= 0.5 * (1.0 + 1e-9)
    assert run_offline(load_scenario("paper_nominal"), "pd_adrc",
                       duration=0.5).joints["hip"]["iau"] > 5.0


def test_a_noisy_run_is_reproducible_from_its_seed():
    realistic = load_scenario("clinical_realistic")
    reseeded = load_scenario("clinical_realistic", {"exo_plant": {"encoder.seed": 2}})
    first, again = (run_offline(realistic, "pd_adrc", duration=0.5) for _ in range(2))
    other = run_offline(reseeded, "pd_adrc", duration=0.5)
    assert first.joints == again.joints
    assert first.joints["hip"]["rmse"] != other.joints["hip"]["rmse"]


def test_clinical_realistic_is_clinical_stride_on_a_realistic_leg():
    realistic, stride = load_scenario("clinical_realistic"), load_scenario("clinical_stride")
    plant = realistic.plant
    assert not (plant.actuator.ideal or plant.friction.ideal or plant.encoder.ideal)
    assert plant.encoder.counts_per_revolution == 2 ** 14
    for node in ("exo_controller", "exo_metrics"):
        assert realistic.parameters[node] == stride.parameters[node]
    # and the soft start a device eases into the gait with
    assert realistic.parameters["exo_trajectory"] == dict(stride.parameters["exo_trajectory"],
                                                          start_ramp=1.0)


def test_clinical_uncertain_is_clinical_realistic_with_a_heavier_nominal_model():
    uncertain, realistic = load_scenario("clinical_uncertain"), load_scenario("clinical_realistic")
    for node in ("exo_plant", "exo_trajectory", "exo_metrics"):
        assert uncertain.parameters[node] == realistic.parameters[node]
    nominal, plant = uncertain.controller.nominal_model, uncertain.plant.model.params
    for name in ("m1", "m2", "I1", "I2"):
        assert getattr(nominal, name) == pytest.approx(1.3 * getattr(plant, name))
    assert (nominal.r1, nominal.r2) == (plant.r1, plant.r2)
