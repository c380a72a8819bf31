"""exo compare's table (exo_analysis.compare)."""
import json

import numpy as np
import pytest

from exo_analysis import compare
from exo_sim.offline import run_offline
from exo_sim.scenario import load_scenario


@pytest.fixture(scope="module")
def rows():
    return compare.compare(("clinical_stride",), ("pd_adrc", "sm_adrc"))


@pytest.mark.e2e
def test_each_row_holds_the_engine_s_indices_and_the_stability_verdict(rows):
    pd = rows[0]
    engine = run_offline(load_scenario("clinical_stride"), "pd_adrc")
    for joint in ("hip", "knee"):
        for index in ("rmse", "max_abs_error", "iau", "tv_u"):
            assert pd.joints[joint][index] == engine.joints[joint][index]
    assert pd.joints["hip"]["saturated_share"] == engine.saturated_ticks[0] / engine.samples
    assert pd.stable and pd.largest_radius < 1.0 and pd.outcome == "completed"


def test_the_peak_torque_is_the_largest_applied_torque_within_the_limit(rows):
    limit = load_scenario("clinical_stride").controller.gains.torque_limit
    for row in rows:
        for i, joint in enumerate(("hip", "knee")):
            assert row.joints[joint]["peak_torque"] == np.abs(row.torque[:, i]).max()
            assert 0.0 < row.joints[joint]["peak_torque"] <= limit[i]


def test_an_unstable_law_is_marked_in_the_table():
    rows = compare.compare(("paper_match_nominal",), ("pd_adrc",))
    assert not rows[0].stable
    assert all("**unstable**" in line for line in compare.table(rows)[2:])


def test_write_gives_the_table_the_json_and_a_torque_figure(rows, tmp_path):
    written = compare.write(tmp_path, rows, 1.5)
    assert [p.name for p in written] == ["compare.md", "compare.json",
                                         "torques_clinical_stride.png"]
    document = json.loads((tmp_path / "compare.json").read_text())
    assert [(r["scenario"], r["controller"]) for r in document["runs"]] == [
        ("clinical_stride", "pd_adrc"), ("clinical_stride", "sm_adrc")]
    assert "| clinical_stride | sm_adrc | knee |" in (tmp_path / "compare.md").read_text()
