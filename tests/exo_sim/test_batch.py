"""The batch engine equals the offline engine, leg by leg."""
import math
import zlib
from dataclasses import replace

import numpy as np
import pytest

from exo_common.errors import Diverged, UsageError
from exo_common.ops import ARRAY
from exo_common.stamps import JOINTS
from exo_controller.adrc import CONTROLLER_TYPES, AdrcController
from exo_metrics.accumulator import INDICES
from exo_plant.model import PlantParams
from exo_sim.batch import COLUMNS, Leg, run_batch, scenario_for_leg, stacked
from exo_sim.offline import run_offline
from exo_sim.patients import sample_population
from exo_sim.scenario import list_scenarios, load_scenario

# long enough for the disturbances (from 2 s) and the stride's second step
DURATION = {"exo_trajectory": {"duration": 2.2}}
SCALED = ("L1", "L2", "r1", "r2", "m1", "m2", "I1", "I2")


def random_legs(count: int, seed: int) -> list[Leg]:
    """Legs within 20 % of Table I, each with a nominal model within 5 % of its own."""
    rng = np.random.default_rng(seed)
    base = PlantParams()
    legs = []
    for _ in range(count):
        plant = {f: getattr(base, f) * rng.uniform(0.8, 1.2) for f in SCALED}
        nominal = {f: v * rng.uniform(0.95, 1.05) for f, v in plant.items()}
        legs.append(Leg(replace(base, **plant), replace(base, **nominal)))
    return legs


def offline_row(scenario, leg, law) -> dict[str, float]:
    """What the batch reports for ``leg``, from the offline engine's run of it alone."""
    run = run_offline(scenario_for_leg(scenario, leg), law, trace=True)
    row = {}
    for j, joint in enumerate(JOINTS):
        row.update({f"{joint}_{index}": run.joints[joint][index] for index in INDICES})
        row[f"{joint}_peak_torque"] = float(np.max(np.abs(run.torques[:, j])))
        row[f"{joint}_saturated_ticks"] = float(run.saturated_ticks[j])
    row["diverged_time"] = math.nan
    row["safety_fault_time"] = (run.safety_fault["time"] if run.safety_fault else math.nan)
    return row


def assert_rows_equal(batch, legs, scenario, law):
    for i, leg in enumerate(legs):
        expected = offline_row(scenario, leg, law)
        for name in COLUMNS:
            got = batch.columns[name][i]
            want = expected[name]
            if math.isnan(want):
                assert math.isnan(got), (law, i, name, got)
            else:  # relative 1e-9 (the engines agree to the bit on this host)
                assert got == pytest.approx(want, rel=1e-9, abs=1e-300), (law, i, name)


# every law on the realistic leg with a mismatched model in make test; the full matrix of
# scenarios and laws in make test-slow
KEPT_SCENARIOS = ("clinical_uncertain",)


@pytest.mark.parametrize("name, law", [
    (name, law) if name in KEPT_SCENARIOS else pytest.param(name, law, marks=pytest.mark.slow)
    for name in list_scenarios() for law in CONTROLLER_TYPES])
def test_a_batch_of_five_legs_equals_five_offline_runs(name, law):
    scenario = load_scenario(name, DURATION)
    legs = random_legs(5, seed=zlib.crc32(f"{name} {law}".encode()))
    assert_rows_equal(run_batch(scenario, legs, law), legs, scenario, law)


@pytest.mark.parametrize("law", [law if law == "pd_adrc" else
                                 pytest.param(law, marks=pytest.mark.slow)
                                 for law in CONTROLLER_TYPES])
def test_a_batch_of_one_leg_equals_its_offline_run(law):
    scenario = load_scenario("clinical_uncertain", DURATION)
    (leg,) = random_legs(1, seed=7)
    assert_rows_equal(run_batch(scenario, [leg], law), [leg], scenario, law)


def test_a_latched_safety_fault_zeroes_only_its_legs_torque_from_its_sample():
    # PID on the realistic leg: three of these patients leave a limit, each at its own sample
    scenario = load_scenario("clinical_uncertain", DURATION)
    legs = [patient.leg for patient in sample_population(8, seed=1)]
    batch = run_batch(scenario, legs, "pid")
    faulted = np.isfinite(batch.columns["safety_fault_time"])
    assert 0 < faulted.sum() < len(legs)
    assert len(set(batch.columns["safety_fault_time"][faulted])) == faulted.sum()
    assert_rows_equal(batch, legs, scenario, "pid")


def test_a_diverging_leg_is_marked_at_the_sample_the_offline_engine_fails_and_the_others_run_on():
    # a nominal model 10 times the leg's: the observer's input gain 10 times too high for it
    scenario = load_scenario("stride_nominal", {
        **DURATION, "exo_controller": {"torque_limit": [1.0e9, 1.0e9]}})
    leg = PlantParams()
    overweight = replace(leg, **{f: getattr(leg, f) * 10.0 for f in ("m1", "m2", "I1", "I2")})
    legs = [Leg(leg, leg), Leg(leg, overweight)]
    batch = run_batch(scenario, legs, "pd_adrc")
    assert math.isnan(batch.columns["diverged_time"][0])
    at = batch.columns["diverged_time"][1]
    alone = scenario_for_leg(scenario, legs[1])
    run_offline(alone, "pd_adrc", duration=at)  # up to the sample before: no divergence
    with pytest.raises(Diverged):
        run_offline(alone, "pd_adrc", duration=at + scenario.plant.dt)
    assert all(math.isnan(batch.columns[name][1]) for name in COLUMNS[:-2])
    assert_rows_equal(batch, legs[:1], scenario, "pd_adrc")


def test_the_controller_reports_which_legs_law_torque_was_not_finite_before_the_clamp():
    scenario = load_scenario("stride_nominal")
    nominal = scenario.controller.nominal_model
    controller = AdrcController(scenario.controller.gains, "pd_adrc",
                                stacked([nominal, nominal]), scenario.plant.dt, ops=ARRAY)
    reference = (0.1, 0.0, 0.0, -0.2, 0.0, 0.0)
    q1, q2 = np.array([0.1, 0.1]), np.array([-0.2, -0.2])
    controller.compute(q1, q2, reference, scenario.plant.dt, (0.0, 0.0))
    state = list(controller.state())
    state[2] = np.array([-1e308, 0.0])  # the hip observer's disturbance estimate, leg 0
    controller.set_state(state)
    with np.errstate(over="ignore"):  # the overflow is the point
        u1, u2 = controller.compute(q1, q2, reference, scenario.plant.dt, (0.0, 0.0))
    assert controller.finite_torque.tolist() == [False, True]
    assert np.isfinite(u1).all()  # clamped to the limit: only finite_torque tells


# options no shipped scenario sets, on sampled patients
OPTIONS = {
    "payload": {"exo_plant": {"disturbance.type": "payload", "disturbance.joint": "knee",
                              "disturbance.magnitude": 2.0, "disturbance.start_time": 1.0}},
    "euler observer": {"exo_controller": {"eso.discretization": "euler",
                                          "eso.bandwidth": [98.0, 98.0]}},
    "tanh switching": {"exo_controller": {"sm.switching": "tanh"}},
    "feedforward": {"exo_controller": {"pd.feedforward": True}},
    "command delay 3": {"exo_plant": {"command_delay": 3}},
}


@pytest.mark.parametrize("option", OPTIONS)
def test_a_batch_of_sampled_patients_equals_their_offline_runs_with(option):
    overrides = {**DURATION, **OPTIONS[option]}
    scenario = load_scenario("stride_nominal", overrides)
    law = "sm_adrc" if option == "tanh switching" else "pd_adrc"
    legs = [patient.leg for patient in sample_population(5, seed=11)]
    assert_rows_equal(run_batch(scenario, legs, law), legs, scenario, law)


def test_legs_of_two_model_variants_are_refused():
    paper = replace(PlantParams(), variant="paper")
    with pytest.raises(UsageError, match="model.variant"):
        run_batch(load_scenario("paper_nominal", DURATION),
                  [Leg(PlantParams(), PlantParams()), Leg(paper, paper)])


def test_progress_reaches_every_leg():
    seen = []
    run_batch(load_scenario("paper_nominal", {"exo_trajectory": {"duration": 1.5}}),
              random_legs(3, seed=1), progress=lambda done, total: seen.append((done, total)))
    assert seen[0] == (0, 3) and seen[-1] == (3, 3)
    assert [done for done, _ in seen] == sorted(done for done, _ in seen)
