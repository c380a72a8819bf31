"""exo paper: cells come from the runs, figures are PNGs, verdicts follow the numbers."""
import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.image import imread
from PIL import Image

from exo_analysis import paper, stability
from exo_analysis import report as report_md
from exo_analysis.paper import DisturbanceEffect, Finding, RunSummary, verdicts
from exo_sim.scenario import load_scenario
from exo_trajectory.limits import JointLimits
from exo_trajectory.profiles import CgaPaper
from tests.cliutil import exo


def _exo_subprocess(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "exo_cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def _metrics(out, scenario, law):
    return json.loads((out / "runs" / f"{scenario}_{law}" / "metrics.json").read_text())


def _assert_a_valid_png(path):
    image = imread(path)  # decodes it (matplotlib reads PNG through Pillow, its dependency)
    assert image.ndim == 3 and image.shape[2] in (3, 4) and min(image.shape[:2]) > 100, path
    assert np.ptp(image[..., :3]) > 0, f"{path}: a blank image"


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """exo paper's eighteen graph runs of 2.5 s, through a --params-file that sets a
    default (no number changes), and its population section on 3 patients: each test that
    uses them is marked ros."""
    out = tmp_path_factory.mktemp("paper")
    params = out.parent / f"{out.name}_params.yaml"
    params.write_text("exo_metrics:\n  ros__parameters: {publish_period: 0.1}\n")
    result = _exo_subprocess("paper", "--out", str(out), "--duration", "2.5",
                             "--params-file", str(params), "--population", "3")
    assert result.returncode == 0, result.stderr
    return out, result.stdout


@pytest.mark.ros
@pytest.mark.slow
def test_the_report_names_the_params_file_its_runs_had(report):
    out, _ = report
    header = (out / "report.md").read_text().splitlines()[2]
    assert header.endswith(f"then `{out.parent / f'{out.name}_params.yaml'}`.")


@pytest.mark.ros
@pytest.mark.slow
def test_one_progress_line_per_run_and_the_report_path_last(report):
    out, stdout = report
    lines = stdout.strip().splitlines()
    assert len([line for line in lines if re.match(r"\[\s*\d+/18\]", line)]) == 18
    assert lines[-1] == f"report: {out / 'report.md'}"


@pytest.mark.ros
@pytest.mark.slow
def test_every_table_cell_is_the_runs_metrics_json_or_the_papers(report):
    out, _ = report
    text = (out / "report.md").read_text()
    printed = paper.load_paper_tables()["tables"]
    checked = 0
    for scenario, key in [pair for group in (paper.PAPER_MATCH, paper.PAPER) for pair in
                          zip(group.scenarios, paper.PAPER_SCENARIOS.values(), strict=True)]:
        for law in paper.LAWS:
            document = _metrics(out, scenario, law)
            for joint in paper.JOINTS:
                row = next(line for line in text.splitlines()
                           if line.startswith(f"| {paper.LAW_NAMES[law]} | {joint} |")
                           and text.index(line) > text.index(f"(`{scenario}`)"))
                cells = [c.strip() for c in row.strip("|").split("|")][2:]
                for i, index in enumerate(paper.TABLE_INDICES):
                    ours, theirs = document["joints"][joint][index], printed[key][law][joint][index]
                    assert cells[3 * i:3 * i + 3] == [paper.compact(ours), paper.compact(theirs),
                                                      paper.compact(ours / theirs)], \
                        (scenario, law, joint, index)
                    checked += 1
    assert checked == 2 * 3 * 2 * 2 * 4


@pytest.mark.parametrize("section, scenarios", [
    ("## The reproduction: the paper-matching configuration: the paper's claims",
     paper.PAPER_MATCH),
    ("## The stable defaults: the paper's claims", paper.PAPER),
    ("## Our extension", paper.STRIDE)])
@pytest.mark.ros
@pytest.mark.slow
def test_the_numbers_of_the_verdicts_are_the_runs_metrics_json(report, section, scenarios):
    out, _ = report
    text = (out / "report.md").read_text()
    part = text[text.index(section):]
    claims = paper.load_paper_tables()["claims"]

    def row(claim):
        return next(line for line in part.splitlines() if line.startswith(f"| {claims[claim]} |"))

    for scenario in scenarios.scenarios:
        document = {law: _metrics(out, scenario, law)["joints"] for law in paper.LAWS}
        for joint in paper.JOINTS:
            for claim, index in ((0, "rmse"), (1, "tv_u")):
                pd, sm = (document[law][joint][index] for law in paper.LAWS)
                assert f"{scenario} {joint}: PD {pd:.4g}, SM {sm:.4g}" in row(claim), \
                    (scenario, joint, index)
        for law in paper.LAWS:
            hip, knee = (document[law][joint]["iau"] for joint in paper.JOINTS)
            assert f"{scenario} {paper.LAW_NAMES[law]}: hip {hip:.4g}, knee {knee:.4g}" in row(4)


@pytest.mark.ros
@pytest.mark.slow
def test_the_largest_errors_are_those_of_the_runs(report):
    out, _ = report
    text = (out / "report.md").read_text()
    for scenario in (group.nominal for group in paper.RUN_SETS):
        for law in paper.LAWS:
            document = _metrics(out, scenario, law)["joints"]
            for joint in paper.JOINTS:
                row = next(line for line in text.splitlines() if line.startswith(
                    f"| {scenario} | {paper.LAW_NAMES[law]} | {joint} | "))
                whole_run = row.strip("|").split("|")[7].strip()
                assert whole_run == f"{document[joint]['max_abs_error']:.4g}", (scenario, law)


@pytest.mark.ros
@pytest.mark.slow
def test_every_figure_is_a_png_and_linked_from_the_report(report):
    out, _ = report
    text = (out / "report.md").read_text()
    figures = sorted((out / "figures").glob("*.png"))
    # Figs. 4-11, effects, torques, estimates, stride, stability
    assert len(figures) >= 8 + 6 + 7 + 10 + 4 + 4
    for figure in figures:
        _assert_a_valid_png(figure)
        assert f"figures/{figure.name}" in text
    for number in range(4, 12):
        assert f"fig{number:02d}_" in text
    for scenario in (s for group in paper.RUN_SETS for s in group.disturbed):
        assert f"figures/effect_{scenario}.png" in text


@pytest.mark.ros
@pytest.mark.slow
def test_every_run_left_a_bag_and_metrics_json(report):
    out, _ = report
    for scenario in (s for group in paper.RUN_SETS for s in group.scenarios):
        for law in paper.LAWS:
            assert (out / "bags" / f"{scenario}_{law}" / "metadata.yaml").is_file()
            assert (out / "runs" / f"{scenario}_{law}" / "metrics.json").is_file()


def _section(text, heading):
    """The part of ``text`` from ``heading`` to the next section."""
    return text[text.index(heading):].split("\n## ", 1)[0]


@pytest.mark.ros
@pytest.mark.slow
def test_each_stability_verdict_is_that_of_the_runs_configuration(report):
    out, _ = report
    text = (out / "report.md").read_text()
    for group, heading in ((paper.PAPER_MATCH, "## The reproduction: the paper-matching "
                                               "configuration: stability"),
                           (paper.PAPER, "## The stable defaults: stability"),
                           (paper.STRIDE, "## The stride: stability")):
        section = _section(text, heading)
        scenario = load_scenario(group.nominal, {"exo_trajectory": {"duration": 2.5}})
        for law in paper.LAWS:
            expected = stability.analyse(scenario, law)
            row = next(line for line in section.splitlines()
                       if line.startswith(f"| {group.nominal} | {paper.LAW_NAMES[law]} |"))
            cells = [c.strip() for c in row.strip("|").split("|")]
            assert cells[2:4] == [f"**{expected.verdict()}**",
                                  f"{expected.radius.max():.5f}"], (group.nominal, law)
            for interval in expected.intervals:
                assert report_md._cell(interval.describe()) in row


@pytest.mark.ros
@pytest.mark.slow
def test_the_paper_match_pd_adrc_is_reported_unstable_with_its_figure(report):
    out, stdout = report
    text = (out / "report.md").read_text()
    section = _section(text, "## The reproduction: the paper-matching configuration: "
                             "stability")
    assert "**Not a stable configuration.**" in section
    assert "(figures/stability_paper_match_nominal_pd_adrc.png)" in section
    assert "Every run of this configuration passes" in _section(
        text, "## The stable defaults: stability")
    assert re.search(r"^paper-matching \(the reproduction\): stability: paper_match_nominal "
                     r"PD-ADRC: UNSTABLE, .*; unstable 0\.000-", stdout, re.M)
    assert "\nstable defaults: stability: paper_nominal PD-ADRC: stable, " in stdout


@pytest.mark.ros
@pytest.mark.slow
def test_the_console_gives_each_configurations_verdicts(report):
    _, stdout = report
    claims = paper.load_paper_tables()["claims"]
    for label in ("paper-matching (the reproduction)", "stable defaults",
                  "stride (our extension)"):
        printed = [line for line in stdout.splitlines() if line.startswith(f"{label}: claim: ")]
        assert [line.split(": ")[2] for line in printed] == claims, label


@pytest.mark.ros
@pytest.mark.slow
def test_the_report_regenerates_from_the_bags_alone(report):
    out, _ = report
    before = (out / "report.md").read_text().split("\n", 3)[3]  # past the timestamp line
    result = _exo_subprocess("paper", "--out", str(out), "--from-bags", "--population", "3",
                             timeout=300)
    assert result.returncode == 0, result.stderr
    assert (out / "report.md").read_text().split("\n", 3)[3] == before


@pytest.mark.ros
@pytest.mark.slow
def test_exo_plot_draws_the_figures_of_one_bag_beside_it(report):
    out, _ = report
    bag = out / "bags" / "paper_hip_disturbance_sm_adrc"
    result = _exo_subprocess("plot", str(bag), timeout=120)
    assert result.returncode == 0, result.stderr
    figures = bag.parent / f"{bag.name}_figures"
    names = sorted(p.name for p in figures.glob("*.png"))
    assert names == sorted(["hip_tracking.png", "hip_error.png", "knee_tracking.png",
                            "knee_error.png", "torques.png", "disturbance_estimate.png",
                            "motion_strip.png"])
    for figure in figures.glob("*.png"):
        _assert_a_valid_png(figure)
    with Image.open(figures / "motion.gif") as gif:
        assert gif.n_frames == 63  # a frame every 40 ms of the 2.5 s run


@pytest.mark.parametrize("args, named", [(("--from-bags", "--duration", "3"), "--from-bags"),
                                         (("--study", "--duration", "3"), "give --out DIR")])
def test_a_combination_that_would_mislead_is_refused_in_one_line(args, named):
    result = exo("paper", *args)
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.startswith("exo: error: ") and result.stderr.count("\n") == 1
    assert named in result.stderr


@pytest.mark.ros
@pytest.mark.slow
def test_the_report_decides_the_range_of_motion_from_the_limits(report):
    out, _ = report
    limits = load_scenario("paper_nominal").trajectory.limits
    statement = paper.range_statement("The literal fit `cga_paper`", CgaPaper(), limits)
    assert statement in (out / "report.md").read_text()
    assert f"knee below {math.degrees(limits.position_min[1]):.0f} deg" in statement


def test_an_oscillation_s_frequency_is_found_above_the_reference_s_content():
    t = np.arange(0.0, 1.0, 1e-3)
    slow = 200.0 * np.sin(2 * math.pi * 1.5 * t) + 50.0 * t  # a gait-like torque
    torque = slow + 5.0 * np.exp(3.0 * t) * np.sin(2 * math.pi * 30.0 * t)
    assert report_md.oscillation_frequency(t, torque, 0.2, 1.0) == pytest.approx(30.0, abs=1.3)
    assert report_md.oscillation_frequency(t, torque, 0.2, 0.21) is None  # too short to tell


def test_a_time_is_placed_against_the_unstable_intervals():
    times = np.arange(0.0, 1.0, 0.005)
    radius = np.where((times >= 0.3) & (times <= 0.6), 1.01, 0.99)
    report = stability.StabilityReport("s", "pd_adrc", 1e-3, "", times, radius,
                                       np.full(len(times), 30.0),
                                       stability.unstable_intervals(times, radius,
                                                                    np.full(len(times), 30.0)))
    assert report_md._when(0.1, report) == ("before any unstable interval", None)
    assert report_md._when(0.4, report)[0] == "inside the unstable interval 0.300-0.600 s"
    assert report_md._when(0.625, report)[0] == \
        "25 ms after the unstable interval 0.300-0.600 s ends"


def test_the_range_of_motion_statement_follows_the_limits():
    wide = JointLimits((-4.0, -4.0), (4.0, 4.0), (30.0, 30.0))
    narrow = JointLimits((-4.0, -4.0), (0.1, 4.0), (30.0, 30.0))  # hip up to 6 deg
    assert paper.range_statement("p", CgaPaper(), wide) == \
        "p stays within the configured range of motion; it stays within the speed limits."
    assert paper.range_statement("p", CgaPaper(), narrow).startswith(
        "p leaves the configured range of motion: hip above 6 deg")


# -- verdicts from numbers ----------------------------------------------------------
def _joints(rmse, tv_u, tv_e, iau_knee):
    return {joint: {"rmse": rmse, "tv_u": tv_u, "tv_e": tv_e, "iau": iau}
            for joint, iau in (("hip", 10.0), ("knee", iau_knee))}


def _results(sm_rmse=0.01, sm_tv_u=1.0, sm_tv_e=0.1, sm_peak=(0.2, 0.2), sm_decay=0.05,
             iau_knee=5.0):
    results = {}
    for scenario in paper.PAPER.scenarios:
        disturbed = scenario in paper.NOMINAL_OF
        results[scenario] = {
            "pd_adrc": RunSummary(_joints(0.02, 2.0, 0.2, iau_knee), 8.0, (0.1, 0.1),
                                  DisturbanceEffect("hip", 1e-3, 0.1) if disturbed else None),
            "sm_adrc": RunSummary(_joints(sm_rmse, sm_tv_u, sm_tv_e, iau_knee), 8.0, sm_peak,
                                  DisturbanceEffect("hip", 1e-3, sm_decay) if disturbed else None)}
    return results


CLAIMS = list(paper.CLAIM_CHECKS)


@pytest.mark.parametrize("claim, changed, finding", [
    (0, {"sm_rmse": 0.03}, Finding.FAILS),
    (1, {"sm_tv_u": 3.0}, Finding.ONE_READING), (1, {"sm_tv_e": 0.3}, Finding.ONE_READING),
    (1, {"sm_tv_u": 3.0, "sm_tv_e": 0.3}, Finding.FAILS),
    (2, {"sm_decay": 0.2}, Finding.FAILS), (3, {"sm_peak": (0.05, 0.2)}, Finding.FAILS),
    (4, {"iau_knee": 20.0}, Finding.FAILS)])
def test_a_verdict_follows_its_numbers(claim, changed, finding):
    (holding,) = verdicts(_results(), [CLAIMS[claim]])
    (changed_verdict,) = verdicts(_results(**changed), [CLAIMS[claim]])
    assert holding.finding is Finding.HOLDS and changed_verdict.finding is finding
    assert holding.evidence != changed_verdict.evidence


@pytest.mark.parametrize("changed, holds_on, fails_on", [
    ({"sm_tv_u": 3.0}, "the tracking error", "the torque"),
    ({"sm_tv_e": 0.3}, "the torque", "the tracking error")])
def test_the_chattering_verdict_says_on_which_signal_it_holds(changed, holds_on, fails_on):
    (verdict,) = verdicts(_results(**changed), [CLAIMS[1]])
    assert f"**holds on {holds_on}" in verdict.evidence
    assert f"**does not hold on {fails_on}" in verdict.evidence


def test_an_unknown_claim_is_not_assessed():
    (verdict,) = verdicts(_results(), ["SM-ADRC makes coffee"])
    assert verdict.finding is Finding.NOT_ASSESSED


def test_every_claim_of_the_packaged_tables_has_a_check():
    assert set(paper.load_paper_tables()["claims"]) <= set(paper.CLAIM_CHECKS)


def test_the_printed_tables_inconsistency_is_computed():
    rows = paper.printed_inconsistency(paper.load_paper_tables())
    table, law, joint, rmse, ise, implied, ratio = rows[0]
    assert (table, law, joint) == ("II_nominal", "pd_adrc", "hip")
    assert implied == pytest.approx(0.0894 ** 2 * 8) and ratio == pytest.approx(0.0006 / implied)
    assert len(rows) == 12


def test_our_identity_deviation_is_computed_from_our_indices():
    def results(ise):
        joints = {joint: {"rmse": 0.1, "ise": ise} for joint in paper.JOINTS}
        return {"s": {"pd_adrc": RunSummary(joints, 8.0, (0.0, 0.0), None)}}

    assert paper.identity_deviation(results(0.08)) == pytest.approx(0.0, abs=1e-15)
    assert paper.identity_deviation(results(0.04)) == pytest.approx(1.0)


@pytest.mark.ros
@pytest.mark.slow
def test_the_report_has_the_population_section_and_its_figure(report):
    out, _ = report
    text = (out / "report.md").read_text()
    assert "## Across patients: the paper's gains, the stable defaults and tuned gains" in text
    assert "on 3 patients" in text and "runs of 2.5 s" in text
    assert text.count("| stable defaults |") == 5  # one row per law
    _assert_a_valid_png(out / "figures" / "population.png")
