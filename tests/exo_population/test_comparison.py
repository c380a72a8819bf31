"""exo paper's population section: each law's gain sets on one population."""
import numpy as np
import pytest

from exo_controller.adrc import CONTROLLER_TYPES
from exo_population import comparison
from exo_population.tune import Population
from exo_sim.batch import run_batch
from exo_sim.scenario import load_scenario

DURATION = 1.0


@pytest.fixture(scope="module")
def found():
    return comparison.compare(laws=("pd_adrc", "st_adrc"), size=4, seed=5, duration=DURATION)


@pytest.mark.e2e
def test_the_paper_gains_are_compared_for_the_papers_laws_only(found):
    assert "paper" in found["laws"]["pd_adrc"] and "paper" not in found["laws"]["st_adrc"]
    assert all("defaults" in sets for sets in found["laws"].values())


def test_the_defaults_p95_rmse_is_the_populations_own(found):
    scenario = load_scenario(comparison.SCENARIO, {"exo_trajectory": {"duration": DURATION}})
    legs = Population.sample(4, 5).legs
    columns = run_batch(scenario, legs, "st_adrc").columns
    worse = np.maximum(columns["hip_rmse"], columns["knee_rmse"])
    assert found["laws"]["st_adrc"]["defaults"]["rmse_p95"] == pytest.approx(
        np.percentile(worse, 95), rel=1e-12)


def test_the_section_prints_each_sets_figures(found):
    text = "\n".join(comparison.markdown(found, "figures/population.png"))
    assert "on 4 patients (docs/patients.md, seed 5" in text and "runs of 1 s" in text
    defaults = found["laws"]["pd_adrc"]["defaults"]
    assert f"| stable defaults | {defaults['rmse_median']:.3g} | {defaults['rmse_p95']:.3g} |" \
        in text
    assert "![the population's p95 RMSE" in text


@pytest.mark.parametrize("law", CONTROLLER_TYPES)
def test_every_law_ships_tuned_gains_as_a_valid_params_file_for_it(law):
    text = comparison.tuned_file(law).read_text()
    assert f"controller_type: {law}" in text
    scenario = load_scenario(comparison.SCENARIO, params_files=(comparison.tuned_file(law),))
    assert scenario.controller.controller_type == law
    assert comparison.tuned_provenance(law).startswith("exo tune: trial")


def test_the_ratios_survive_a_diverged_population():
    finite = {"rmse_p95": 0.01, "tv_u_p95": 500.0}
    diverged = {"rmse_p95": float("inf"), "tv_u_p95": float("inf")}
    text = comparison._ratios({"defaults": finite, "tuned": diverged})
    assert "not comparable" in text and "inf N m/s against" in text
    assert "2x lower" in comparison._ratios({"defaults": {"rmse_p95": 0.02, "tv_u_p95": 1000.0},
                                             "tuned": finite})
