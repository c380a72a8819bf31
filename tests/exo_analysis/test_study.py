"""The interpretation study's building blocks (the full sweep is exo paper --study)."""
import pytest

from exo_analysis import stability, study
from exo_analysis.paper import (
    JOINTS,
    LAW_NAMES,
    LAWS,
    PAPER_SCENARIOS,
    TABLE_INDICES,
    RunSummary,
    load_paper_tables,
)
from exo_plant.model import ExoskeletonModel, PlantParams
from exo_sim.scenario import load_scenario
from exo_trajectory.profiles import CgaPaper


def test_b0_choices_are_computed_from_the_chosen_model_at_the_start():
    q2 = CgaPaper().sample(0.0)[3]
    for variant in ("paper", "textbook"):
        m11, m12, m22 = ExoskeletonModel(PlantParams(variant=variant)).inertia(q2)
        scalar = study.overrides(study.Choice("1/M_ii(q0)", variant, study.STARTS[0], "zoh",
                                              study.DISTURBANCES[0]), False)["exo_controller"]
        assert scalar["b0"] == pytest.approx([1 / m11, 1 / m22]) and scalar["b0_mode"] == "scalar"
        inverse = study.overrides(study.Choice("(M^-1)_ii(q0)", variant, study.STARTS[0], "zoh",
                                               study.DISTURBANCES[0]), False)["exo_controller"]
        det = m11 * m22 - m12 * m12
        assert inverse["b0"] == pytest.approx([m22 / det, m11 / det])


def test_every_choice_is_a_valid_scenario():
    for levels in [("inertia", "paper", study.STARTS[2], "euler", study.DISTURBANCES[1]),
                   ("1/M_ii(q0)", "textbook", study.STARTS[1], "zoh", study.DISTURBANCES[0])]:
        choice = study.Choice(*levels)
        scenario = load_scenario("paper_knee_disturbance", study.overrides(choice, True))
        assert scenario.plant.model.params.variant == choice.model
        assert scenario.controller.gains.eso_discretization == choice.discretization


def test_the_defaults_are_a_combination_of_the_study():
    assert study.paper_match_choice() == study.Choice("1/M_ii(q0)", "textbook", study.STARTS[0],
                                                  "zoh", study.DISTURBANCES[0])


def test_a_combination_is_scored_on_all_48_printed_cells():
    outcome = study.evaluate(study.paper_match_choice(), load_paper_tables(), duration=2.5)
    assert outcome.results is not None and len(outcome.claims) == 5
    assert len(outcome.ratios) == 48  # every printed cell has its ratio
    other = study.evaluate(study.Choice("inertia", "paper", study.STARTS[2], "zoh",
                                        study.DISTURBANCES[0]), load_paper_tables(), duration=2.5)
    assert other.results["paper_nominal"]["pd_adrc"].joints != \
        outcome.results["paper_nominal"]["pd_adrc"].joints


def test_the_score_counts_every_printed_cell():
    tables = load_paper_tables()

    def outcome(factor):
        results = {s: {law: RunSummary({j: {i: tables["tables"][key][law][j][i] * factor(i)
                                            for i in TABLE_INDICES} for j in JOINTS}, 8.0,
                                        (0, 0), None)
                       for law in LAWS} for s, key in PAPER_SCENARIOS.items()}
        return study.Outcome(None, results, 0, [], study.cell_ratios(results, tables))

    exact = outcome(lambda index: 1.0)
    assert (exact.cells_within_2x, exact.rmse_within_2x, exact.median_log_ratio) == (48, 12, 0.0)
    off = outcome(lambda i: 3.0 if i == "rmse" else 1.5)
    assert (off.cells_within_2x, off.rmse_within_2x) == (36, 0)
    assert off.median_log_ratio == pytest.approx(0.1761, abs=1e-4)


@pytest.fixture(scope="module")
def two_combinations(tmp_path_factory):
    """(outcomes, document, its folder) of a study of the paper-match combination and one
    other, 2.5 s each (a study takes seconds, so the document tests share one)."""
    default = study.paper_match_choice()
    other = study.Choice("inertia", "textbook", study.STARTS[2], "zoh", study.DISTURBANCES[1])
    outcomes = study.sweep([default, other], duration=2.5)
    folder = tmp_path_factory.mktemp("study")
    text = study.write_study(folder / "reproduction.md", outcomes, 2.5).read_text()
    return outcomes, text, folder


@pytest.mark.e2e
def test_the_document_marks_the_printed_cells_the_default_matches(two_combinations):
    outcomes, text, _ = two_combinations
    default = study.paper_match_choice()
    section = text.split("## Which printed cells are matched")[1].split("\n## ")[0]
    matched = set(next(o for o in outcomes if o.choice == default).matched())
    for key in PAPER_SCENARIOS.values():
        for law in LAWS:
            for joint in JOINTS:
                row = next(line for line in section.splitlines() if line.startswith(
                    f"| {key.split('_')[0]} | {LAW_NAMES[law]} | {joint} |"))
                cells = [c.strip() for c in row.strip("|").split("|")][3:]
                for index, cell in zip(TABLE_INDICES, cells, strict=True):
                    assert ("D" in cell.split("·")[-1]) == ((key, law, joint, index) in matched), \
                        (key, law, joint, index, cell)


@pytest.mark.e2e
def test_a_params_file_is_layered_on_every_run_of_the_study_and_named(tmp_path):
    params = tmp_path / "gains.yaml"
    params.write_text("exo_controller:\n  ros__parameters:\n    pd: {kp: [400.0, 900.0]}\n")
    tables = load_paper_tables()
    plain = study.evaluate(study.paper_match_choice(), tables, duration=2.5)
    tuned = study.evaluate(study.paper_match_choice(), tables, duration=2.5, params_files=(params,))
    for scenario in PAPER_SCENARIOS:
        assert tuned.results[scenario]["pd_adrc"].joints != \
            plain.results[scenario]["pd_adrc"].joints, scenario
    text = study.write_study(tmp_path / "reproduction.md", [tuned], 2.5, (params,)).read_text()
    assert f"each scenario with `{params}` (--params-file) layered on it." in text


def test_the_stability_column_is_exo_stability_on_the_nominal_scenario():
    paper_match = study.paper_match_choice()
    inertia = study.Choice("inertia", "textbook", study.STARTS[0], "zoh",
                           study.DISTURBANCES[0])
    for choice, pd_stable in ((paper_match, False), (inertia, True)):
        verdicts = study.stability_of(choice, duration=2.5)
        scenario = load_scenario("paper_match_nominal", study.overrides(choice, False))
        for law in LAWS:
            report = stability.analyse(scenario, law, stability.SURVEY_EVERY, 2.5)
            assert verdicts[law] == study.StabilityVerdict.of(report), (choice, law)
        assert verdicts["pd_adrc"].stable is pd_stable


def test_the_stability_cache_keeps_apart_what_enters_the_linearisation():
    cache = {}
    scalar = study.stability_of(study.paper_match_choice(), 2.5, cache=cache)
    for b0, model, discretization in (("inertia", "textbook", "zoh"),
                                      ("1/M_ii(q0)", "paper", "zoh"),
                                      ("1/M_ii(q0)", "textbook", "euler")):
        other = study.stability_of(study.Choice(b0, model, study.STARTS[0], discretization,
                                                study.DISTURBANCES[0]), 2.5, cache=cache)
        assert other["pd_adrc"].largest != scalar["pd_adrc"].largest, (b0, model)
    assert len(cache) == 4 * len(LAWS)


def test_the_document_gives_each_combinations_stability_and_the_paper_match_figure(
        two_combinations):
    outcomes, text, tmp_path = two_combinations
    ranking = text.split("## The combinations, best first")[1].split("\n## ")[0]
    for outcome in outcomes:
        row = next(line for line in ranking.splitlines()
                   if f"| {' | '.join(outcome.choice.levels())} |" in line)
        assert row.endswith(" | ".join(outcome.stability[law].cell() for law in LAWS) + " |")
    assert "**UNSTABLE** (" in ranking and "stable (0." in ranking
    section = text.split("## The paper-matching configuration's stability")[1]
    assert "--controller pd_adrc`: UNSTABLE, largest |z| 1.00" in section
    assert f"]({study.FIGURE.as_posix()})" in section
    assert (tmp_path / study.FIGURE).stat().st_size > 0


def test_a_combination_without_a_linearisation_keeps_the_reason(monkeypatch):
    def refuse(scenario, law, every, duration):
        raise stability.NotLinearisable(f"{law}: no way")

    monkeypatch.setattr(stability, "analyse", refuse)
    verdicts = study.stability_of(study.paper_match_choice(), 2.5)
    assert [verdicts[law].note for law in LAWS] == [f"{law}: no way" for law in LAWS]
    assert all(v.stable is None and v.cell() == "not linearisable" for v in verdicts.values())
