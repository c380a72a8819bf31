"""exo tune: reproducible from its seed, resumable, its best.yaml runs through exo offline,
its refusals, its infeasible trials (small studies on a 1.5 s clinical_uncertain)."""
from __future__ import annotations

import csv
import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from exo_common.errors import UsageError
from exo_common.params import default_of
from exo_common.stamps import JOINTS
from exo_controller.adrc import CONTROLLER_PARAM_SPECS, CONTROLLER_TYPES
from exo_controller.laws import LAW_PARAM_SPECS
from exo_population import evaluation as scoring
from exo_population import spaces, tune
from exo_sim.scenario import load_scenario
from tests.cliutil import exo

SHORT = "exo_trajectory:\n  ros__parameters:\n    duration: 1.5\n"
BATCH = "3"  # so that 4 trials span two batches, and 2 then 4 resumes mid-batch


@pytest.fixture(scope="module", autouse=True)
def modelled_early():
    """TPE models the history from the third trial on (not the eleventh): the fourth
    trial depends on the first three, so a resumed study that sampled from the wrong
    history would differ."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(tune, "N_STARTUP_TRIALS", 2)
        yield


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    path = tmp_path_factory.mktemp("params") / "short.yaml"
    path.write_text(SHORT, encoding="utf-8")
    return path


def study(out, short, trials=4, *extra, seed="1"):
    """exo tune pd_adrc on 3 patients; the CompletedProcess."""
    return exo("tune", "--controller", "pd_adrc", "--population", "3", "--seed", seed,
               "--trials", str(trials), "--batch", BATCH, "--params-file", str(short),
               "--out", str(out), *extra)


def table(path):
    with path.open(encoding="utf-8", newline="") as stream:
        return list(csv.DictReader(stream))


@pytest.fixture(scope="module")
def first(tmp_path_factory, short):
    """A 4-trial study's folder."""
    out = tmp_path_factory.mktemp("first")
    done = study(out, short)
    assert done.returncode == 0, done.stderr
    return out


@pytest.mark.slow
def test_a_study_is_reproducible_from_its_seed(first, short, tmp_path):
    again = study(tmp_path / "again", short)
    assert again.returncode == 0, again.stderr
    rows = table(first / "trials.csv")
    assert len(rows) == 4 and [row["state"] for row in rows] == ["COMPLETE"] * 4
    assert (tmp_path / "again" / "trials.csv").read_text() == \
        (first / "trials.csv").read_text()
    assert len({row["param.wc_hip"] for row in rows}) == 4  # four different trials
    other = study(tmp_path / "other", short, 4, seed="2")
    assert other.returncode in (0, 1), other.stderr
    assert table(tmp_path / "other" / "trials.csv")[0]["param.wc_hip"] != \
        rows[0]["param.wc_hip"]


@pytest.mark.e2e
def test_best_yaml_runs_through_exo_offline_with_the_trials_numbers(first, short, tmp_path):
    chosen = [row for row in table(first / "pareto.csv") if row["chosen"] == "True"]
    assert len(chosen) == 1
    done = exo("offline", "--scenario", "clinical_uncertain", "--params-file", str(short),
               "--params-file", str(first / "best.yaml"), "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr
    document = json.loads((tmp_path / "metrics.json").read_text())
    assert document["controller"] == "pd_adrc"
    for joint in ("hip", "knee"):
        for index in ("rmse", "tv_u"):
            assert document["joints"][joint][index] == pytest.approx(
                float(chosen[0][f"nominal_{joint}_{index}"]), rel=1e-9)


@pytest.mark.slow
def test_resuming_gives_the_trials_of_one_run(first, short, tmp_path):
    out = tmp_path / "resumed"
    assert study(out, short, 2).returncode == 0
    assert len(table(out / "trials.csv")) == 2
    resumed = study(out, short, 4)
    assert resumed.returncode == 0, resumed.stderr
    assert "2 of 4 trials done" in resumed.stdout
    assert "evaluating the stable defaults" not in resumed.stdout  # stored in the study
    assert (out / "trials.csv").read_text() == (first / "trials.csv").read_text()


@pytest.mark.slow
def test_parallel_trials_on_dask_equal_local(first, short, tmp_path):
    done = study(tmp_path / "dask", short, 4, "--engine", "dask", "--workers", "2")
    assert done.returncode == 0, done.stderr
    assert "LocalCluster of 2 worker processes" in done.stdout
    assert (tmp_path / "dask" / "trials.csv").read_text() == \
        (first / "trials.csv").read_text()


@pytest.mark.parametrize("options, named", [
    (("--trials", "0"), "--trials"),
    (("--population", "0"), "--population"),
    (("--seed", "-1"), "--seed"),
    (("--controller", "bang_bang"), "--controller"),
    (("--scenario", "no_such_scenario"), "no_such_scenario"),
    (("--batch", "0"), "--batch"),
    (("--storage", "not a url"), "--storage"),
    (("--storage", "sqlite:////no/such/folder/study.db"), "--storage"),
    (("--workers", "2"), "--workers"),
    (("--engine", "dask", "--scheduler", "localhost:8786"), "--scheduler"),
])
def test_bad_options_are_refused_in_one_line(short, tmp_path, options, named):
    base = {"--controller": "pd_adrc", "--population": "3", "--seed": "1", "--trials": "4"}
    given = dict(zip(options[::2], options[1::2], strict=True))
    args = [item for key, value in {**base, **given}.items() for item in (key, value)]
    done = exo("tune", *args, "--params-file", str(short), "--out", str(tmp_path / "out"))
    assert done.returncode == 2
    assert named in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert not (tmp_path / "out" / "trials.csv").exists()


def test_a_stored_study_with_other_settings_is_refused(first, short):
    before = (first / "trials.csv").read_text()
    done = exo("tune", "--controller", "pd_adrc", "--population", "3", "--seed", "1",
               "--trials", "6", "--batch", "2", "--params-file", str(short),
               "--out", str(first))
    assert done.returncode == 2
    assert "--batch" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert (first / "trials.csv").read_text() == before


@pytest.mark.e2e
def test_an_infeasible_trial_keeps_its_reason(short, tmp_path):
    weak = tmp_path / "weak.yaml"
    weak.write_text("exo_controller:\n  ros__parameters:\n    torque_limit: [2.0, 2.0]\n",
                    encoding="utf-8")
    out = tmp_path / "weak"
    done = exo("tune", "--controller", "pd_adrc", "--population", "2", "--seed", "1",
               "--trials", "2", "--params-file", str(short), "--params-file", str(weak),
               "--out", str(out))
    assert done.returncode == 1 and "no feasible trial" in done.stderr
    rows = table(out / "trials.csv")
    assert len(rows) == 2
    for row in rows:
        assert row["feasible"] == "False"
        assert "torque: the command sat at the limit for" in row["reason"]
        assert float(row["constraint_torque"]) > 0.0
    assert not (out / "best.yaml").exists()
    assert table(out / "pareto.csv") == []


def test_every_law_has_a_space_within_its_parameters_ranges():
    assert tuple(tune.SPACES) == CONTROLLER_TYPES
    specs = {spec.name: spec for spec in CONTROLLER_PARAM_SPECS}
    for space in tune.SPACES.values():
        ends = [d.choices if d.choices else (d.low, d.high) for d in space.dimensions]
        for corner in itertools.product(*ends):
            gains = space.gains(dict(zip((d.name for d in space.dimensions), corner,
                                         strict=True)))
            for name, value in gains.items():
                specs[name].validate(value)  # raises outside the range
                assert all(math.isfinite(v) for v in (value if isinstance(value, list)
                                                       else [float(value)]))


def test_the_spaces_observer_bandwidths_keep_forward_euler_stable():
    """The Euler ESO's error matrix I + dt (A - L C), L = [3 w0, 3 w0^2, w0^3], has the
    characteristic polynomial (z - (1 - w0 dt))^3: stable for 0 < w0 dt < 2 (not < 1);
    the spaces' w0 keep below 1 too (spaces.W0)."""
    dt = load_scenario(tune.DEFAULT_SCENARIO).parameters["exo_controller"]["dt"]
    drift = np.diag([1.0, 1.0], k=1)  # A: z1' = z2, z2' = z3 (+ v), z3' = 0
    for w0 in (*spaces.W0, 1.5 / dt, 1.99 / dt, 2.0 / dt):
        error = np.eye(3) + dt * (drift - np.outer([3 * w0, 3 * w0 ** 2, w0 ** 3], [1, 0, 0]))
        assert np.poly(error) == pytest.approx(np.poly([1.0 - w0 * dt] * 3), abs=1e-12)
        decayed = np.linalg.norm(np.linalg.matrix_power(error, 20000)) < 1e-6
        assert decayed == (w0 * dt < 2.0)
    assert 0.0 < min(spaces.W0) * dt and max(spaces.W0) * dt < 1.0


@pytest.mark.parametrize("values, expected", [
    ([1.0] * 20 + [math.inf], 1.0),  # the 95th position is the last 1.0 (numpy: NaN)
    ([1.0] * 19 + [math.inf] * 2, math.inf),  # it is the first inf
    ([1.0] * 20 + [math.inf] * 2, math.inf),  # between a 1.0 and an inf, weight 0.95
    ([1.0] * 21 + [math.inf], 1.0),  # between two 1.0s
    ([math.inf] * 3, math.inf),
    (list(range(1, 22)), 20.0),
    ([1.0, 2.0], 1.95),
])
def test_the_percentile_treats_inf_as_larger_than_everything(values, expected):
    assert scoring._percentile(values) == pytest.approx(expected)


def _evaluation(**changed):
    """A feasible evaluation's fields (as evaluate gives them), with ``changed``."""
    nominal = {name: 0.01 for name in ("hip_rmse", "knee_rmse", "hip_tv_u", "knee_tv_u",
                                       "hip_peak_torque", "knee_peak_torque")}
    return {"rmse_p95": 0.01, "tv_u_p95": 100.0, "clamped_p95": 0.0, "clamped_worst": 0.0,
            "clamped_where": "", "limit_reached": [], "diverged": [], "faulted": [],
            "nominal_failed": None, "nominal": nominal, "radius": 0.9,
            "stability_error": None, "unstable_intervals": 0, **changed}


@pytest.mark.parametrize("failed", ["diverged", "latched a safety fault"])
def test_the_scenarios_own_leg_failing_is_infeasible(failed):
    assert tune.feasible(_evaluation()) and scoring.reasons(_evaluation()) == []
    evaluation = _evaluation(nominal_failed=failed)
    assert scoring.constraints(evaluation)["diverged"] == 1.0
    assert not tune.feasible(evaluation)
    assert scoring.reasons(evaluation) == [f"diverged: the scenario's own leg {failed}"]
    # an evaluation stored before nominal_failed: diverged where its indices are NaN
    old = _evaluation(nominal={**_evaluation()["nominal"], "hip_rmse": math.nan})
    del old["nominal_failed"]
    assert scoring.constraints(old)["diverged"] == 1.0


# paper_nominal (the ideal leg, no safety limits enforced) with unbounded torque and the
# observers' scalar b0 below the leg's (the inertia mode's is [0.313, 3.50]): a loop gain
# above the design's, which nothing stops from diverging
def diverging(folder, b0: str) -> Path:
    path = folder / "diverging.yaml"
    path.write_text("exo_trajectory:\n  ros__parameters:\n    duration: 0.5\n"
                    "exo_controller:\n  ros__parameters:\n"
                    f"    torque_limit: [1.0e9, 1.0e9]\n    b0_mode: scalar\n    b0: {b0}\n",
                    encoding="utf-8")
    return path


def test_a_diverged_patient_is_inf_in_every_objective_and_constraint(tmp_path):
    """With b0 a third of the leg's, two of three patients diverge (their figures are
    NaN): +inf, never NaN, which optuna refuses as a constraint."""
    params = diverging(tmp_path, "[0.1, 1.2]")
    settings = tune.TuneSettings("pd_adrc", scoring.Population.sample(3, 1), 1, tmp_path,
                                 scenario="paper_nominal", params_files=(params,))
    legs, ids = tune._legs(settings)
    evaluation = scoring.evaluate(scoring.TrialTask("pd_adrc", settings.recipe(), ids, legs,
                                                    settings.every))
    # p000002 and the scenario's own leg do not (not within 0.5 s)
    assert evaluation["diverged"] == ["p000000", "p000001"]
    assert [evaluation[name] for name in tune.OBJECTIVES] == [math.inf, math.inf]
    constraints = scoring.constraints(evaluation)
    assert constraints["torque"] == math.inf and constraints["diverged"] == 2.0
    assert math.isfinite(constraints["stability"])  # the scenario's own leg, linearised
    assert "a diverged patient counts as at it throughout" in scoring.reasons(evaluation)[0]


@pytest.mark.e2e
def test_a_study_whose_patients_diverge_completes_and_resumes(tmp_path):
    """With b0 a thirtieth of the leg's every patient diverges, whatever the gains: the
    trials are infeasible, never failed, and the resumed study's TPE (from the third
    trial on here) samples from their +inf constraints."""
    params, out = diverging(tmp_path, "[0.01, 0.1]"), tmp_path / "out"

    def diverging_study(trials):
        return exo("tune", "--controller", "pd_adrc", "--scenario", "paper_nominal",
                   "--population", "3", "--seed", "1", "--trials", str(trials),
                   "--batch", "1", "--params-file", str(params), "--out", str(out))

    first_two = diverging_study(2)
    assert first_two.returncode == 1 and "no feasible trial" in first_two.stderr, \
        first_two.stderr
    resumed = diverging_study(3)
    assert resumed.returncode == 1 and "2 of 3 trials done" in resumed.stdout, resumed.stderr
    rows = table(out / "trials.csv")
    assert [row["state"] for row in rows] == ["COMPLETE"] * 3
    for row in rows:
        assert row["constraint_diverged"] == "4.0"  # the three patients and the own leg
        for name in ("rmse_p95", "tv_u_p95", "constraint_torque"):
            assert row[name] == "inf"


@pytest.mark.e2e
def test_a_study_stored_in_the_earlier_format_is_refused(short, tmp_path):
    """Format 1 scored a diverged patient's time at the limit NaN (or a neighbour's) and
    kept PID's Tt: its trials are not this exo-adrc's."""
    settings = tune.TuneSettings("pd_adrc", scoring.Population.sample(3, 1), 4, tmp_path,
                                 params_files=(short,), batch=int(BATCH))
    stored = tune.open_study(settings, log=lambda line: None).optuna_study
    stored.set_user_attr("identity", {**stored.user_attrs["identity"], "format": 1})
    with pytest.raises(UsageError, match="the study's format"):
        tune.open_study(settings, log=lambda line: None)


@pytest.mark.slow
def test_resuming_after_an_enqueued_trial_never_asked(first, short, tmp_path):
    """The process died between enqueue_trial and ask(): a WAITING trial is left, which
    optuna refuses to tell; opening the study again fails it, and the finished trials are
    the uninterrupted run's (their trial numbers one later)."""
    from exo_population import tune_report

    out = tmp_path / "waiting"
    out.mkdir()
    settings = tune.TuneSettings("pd_adrc", scoring.Population.sample(3, 1), 4, out,
                                 params_files=(short,), batch=int(BATCH))
    opened = tune.open_study(settings, log=lambda line: None)
    opened.optuna_study.enqueue_trial({"wc_hip": 10.0})
    opened = tune.open_study(settings, log=lambda line: None)
    states = [t.state.name for t in opened.optuna_study.get_trials(deepcopy=False)]
    assert states == ["FAIL"]
    assert tune.run_study(opened, tune.LocalTrials(), log=lambda line: None) == 4
    tune_report.write_outputs(opened)
    rows = table(out / "trials.csv")
    assert [row["state"] for row in rows] == ["FAIL"] + ["COMPLETE"] * 4
    expected = table(first / "trials.csv")
    assert [{**row, "trial": ""} for row in rows[1:]] == \
        [{**row, "trial": ""} for row in expected]
    assert [row["trial"] for row in rows[1:]] == ["1", "2", "3", "4"]


def test_best_yaml_repeats_the_unsearched_settings_the_gains_depend_on(first):
    import yaml

    document = yaml.safe_load((first / "best.yaml").read_text())
    parameters = document["exo_controller"]["ros__parameters"]
    assert parameters["b0_mode"] == "inertia"
    assert parameters["b0"] == [0.313262, 3.495754]
    assert parameters["eso"]["discretization"] == "zoh"
    assert "bandwidth" in parameters["eso"]
    assert "sm.switching" in tune.SPACES["sm_adrc"].kept
    assert "pid.tracking_time" not in tune.SPACES["pid"].kept  # a gain: tracking_time()


def _pid_parameters(factor_kp: float, factor_ki: float, factor_kd: float) -> dict:
    """The PID space's parameters at each gain's default times its factor."""
    defaults = {name: default_of(LAW_PARAM_SPECS, f"pid.{name}") for name in ("kp", "ki", "kd")}
    factors = {"kp": factor_kp, "ki": factor_ki, "kd": factor_kd}
    return {**{f"{name}_{joint}": value * factors[name] for name, pair in defaults.items()
               for joint, value in zip(JOINTS, pair, strict=True)},
            "w0_hip": 160.0, "w0_knee": 160.0}


@pytest.mark.parametrize("factors", [(1.0, 1.0, 1.0), (20.0, 20.0, 20.0), (1.0, 20.0, 1.0),
                                     (0.05, 1.0, 20.0), (20.0, 0.05, 0.05)])
def test_pids_tracking_time_follows_its_sampled_gains(factors):
    """Tt = sqrt(Ti Td), Ti = kp / ki, Td = kd / kp (Astrom & Hagglund), as the law's
    default 0.07 s follows it from the default gains (0.0707 s, rounded)."""
    gains = tune.SPACES["pid"].gains(_pid_parameters(*factors))
    for kp, ki, kd, tt in zip(gains["pid.kp"], gains["pid.ki"], gains["pid.kd"],
                              gains["pid.tracking_time"], strict=True):
        assert tt == pytest.approx(math.sqrt((kp / ki) * (kd / kp)), rel=1e-12)
    _, ki_factor, kd_factor = factors
    assert gains["pid.tracking_time"] == pytest.approx(
        [tt * math.sqrt(kd_factor / ki_factor)
         for tt in default_of(LAW_PARAM_SPECS, "pid.tracking_time")], rel=0.02)


def test_pids_tracking_time_without_an_integral_or_a_derivative_is_the_default():
    default = default_of(LAW_PARAM_SPECS, "pid.tracking_time")[0]
    assert spaces.tracking_time(5580.0, 0.0, 228.0, default) == default
    assert spaces.tracking_time(5580.0, 45600.0, 0.0, default) == default
