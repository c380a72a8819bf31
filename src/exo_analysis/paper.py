"""``exo paper``: the paper's numerical study through the graph, and its claims.

Runs the three paper scenarios twice, with the paper-matching controller of the
interpretation study (the ``paper_match_*`` scenarios: the reproduction) and with the
stable defaults (``paper_*``), and the three stride scenarios, each with both laws
through the ROS 2 graph in lockstep and recorded to a bag. Everything in the report is
then computed from the bags: the indices by the code of ``exo bag-metrics``, the
figures and the claims' quantities from the recorded series, and each run's ``exo
stability`` verdict from the configuration its bag recorded (the parameters in its
metadata, not its signals). So a report can always be regenerated from its bags. This
module runs and collects them and checks the paper's claims; :mod:`exo_analysis.report`
writes report.md.
"""
from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np

from exo_common.data import package_file
from exo_common.errors import ExoError
from exo_common.stamps import JOINTS
from exo_sim.results import write_metrics_json
from exo_sim.scenario import load_scenario
from exo_trajectory.limits import check_limits

from . import stability
from .bag import NotABag, bag_metrics
from .series import (
    STARTUP_WINDOW,
    disturbance_response,
    error_total_variation,
    read_series,
    startup_peak,
)

PAPER_TABLES = package_file("exo_analysis", "data/paper_tables.json")
LAWS = ("pd_adrc", "sm_adrc")
PAPER_RUN = 8.0           # s, the length of the paper's runs (its CGA fit spans 0-8 s)
RANGE_SAMPLE_PERIOD = 0.001  # s: the report's ranges of motion are sampled at 1 ms, as it says
RESPONSE_WINDOW = 0.5     # s after a disturbance's onset over which its effect is measured
TABLE_INDICES = ("rmse", "iae", "ise", "iau")

LAW_NAMES = {"pd_adrc": "PD-ADRC", "sm_adrc": "SM-ADRC"}


@dataclass(frozen=True)
class ScenarioSet:
    """A nominal scenario and its disturbed variants: what the claims are checked on."""

    nominal: str
    disturbed: tuple[str, ...]

    @property
    def scenarios(self) -> tuple[str, ...]:
        return (self.nominal, *self.disturbed)


PAPER = ScenarioSet("paper_nominal", ("paper_hip_disturbance", "paper_knee_disturbance"))
STRIDE = ScenarioSet("stride_nominal", ("stride_hip_disturbance", "stride_knee_disturbance"))
# the paper scenarios with the interpretation study's paper-matching controller
PAPER_MATCH = ScenarioSet("paper_match_nominal", ("paper_match_hip_disturbance",
                                                  "paper_match_knee_disturbance"))
# what exo paper runs, in this order: the reproduction, the stable defaults, the stride
RUN_SETS = (PAPER_MATCH, PAPER, STRIDE)
PAPER_SCENARIOS = dict(zip(PAPER.scenarios, ("II_nominal", "III_hip_disturbance",
                                             "IV_knee_disturbance"), strict=True))
NOMINAL_OF = {s: group.nominal for group in RUN_SETS for s in group.disturbed}


class IncompleteBag(ExoError, RuntimeError):
    """A run's bag lacks messages, so a report from it would be wrong; one line."""


@dataclass(frozen=True)
class DisturbanceEffect:
    """The disturbance's effect on the error of the joint it acts on (disturbed minus
    nominal run of the same law), over RESPONSE_WINDOW from its onset."""

    joint: str
    peak: float        # rad
    half_decay: float  # s from the onset; inf if not within the window


@dataclass
class RunSummary:
    """What the report needs of one run."""

    joints: dict                       # {joint: {index: value}}: the indices of exo
    #                                    bag-metrics, and tv_e from the recorded error
    duration: float                    # N dt, s: the T of ISE = RMSE² T
    startup_peak: tuple[float, float]  # max |e| over the first STARTUP_WINDOW, rad
    disturbance: DisturbanceEffect | None  # None for runs without a disturbance


class Finding(Enum):
    HOLDS = "holds"
    ONE_READING = "holds on one reading"  # of a claim with two readings, e.g. chattering
    FAILS = "does not hold"
    NOT_ASSESSED = "not assessed"


@dataclass
class Verdict:
    claim: str
    finding: Finding
    evidence: str


def load_paper_tables() -> dict:
    return json.loads(PAPER_TABLES.read_text())


def run_summary(indices: dict, samples: int, dt: float, t: np.ndarray, error: np.ndarray,
                disturbed: tuple | None = None) -> RunSummary:
    """One run's summary from its ``indices`` (the metrics accumulator's, over ``samples``
    samples of ``dt``) and its recorded error series ``error`` at times ``t``.

    ``disturbed``: (the nominal run's error, the run's Disturbance) for a disturbed run."""
    tv_e = error_total_variation(error, dt)
    joints = {joint: {**indices[joint], "tv_e": tv_e[i]} for i, joint in enumerate(JOINTS)}
    effect = None
    if disturbed is not None:
        nominal, disturbance = disturbed
        peak, half_decay = disturbance_response(
            t, error, nominal, JOINTS.index(disturbance.joint), disturbance.start_time,
            RESPONSE_WINDOW)
        effect = DisturbanceEffect(disturbance.joint, peak, half_decay)
    return RunSummary(joints, samples * dt, startup_peak(t, error), effect)


# -- the claims --------------------------------------------------------------
def _finding(holds: bool) -> Finding:
    return Finding.HOLDS if holds else Finding.FAILS


def _sm_smaller(results, scenarios: ScenarioSet, index: str) -> tuple[bool, str]:
    """Whether SM-ADRC's ``index`` is below PD-ADRC's for both joints in every scenario,
    and the numbers."""
    cells = [(s, j, results[s]["pd_adrc"].joints[j][index], results[s]["sm_adrc"].joints[j][index])
             for s in scenarios.scenarios for j in JOINTS]
    return (all(sm < pd for _, _, pd, sm in cells),
            "; ".join(f"{s} {j}: PD {pd:.4g}, SM {sm:.4g}" for s, j, pd, sm in cells))


def check_rmse(results, scenarios: ScenarioSet = PAPER):
    holds, numbers = _sm_smaller(results, scenarios, "rmse")
    return _finding(holds), f"RMSE (rad) — {numbers}"


CHATTERING_READINGS = (
    ("the tracking error (the paper's text: chattering at the error signals)",
     "tv_e", "TV(e), total variation of the error per second (rad/s)"),
    ("the torque", "tv_u", "TV(u), total variation of the torque per second (N m/s)"))


def check_chattering(results, scenarios: ScenarioSet = PAPER):
    """Read on the error signal, as the paper's text does, and on the torque."""
    held, parts = [], []
    for where, index, what in CHATTERING_READINGS:
        holds, numbers = _sm_smaller(results, scenarios, index)
        held.append(holds)
        parts.append(f"**{'holds' if holds else 'does not hold'} on {where}**: {what} — "
                     f"{numbers}")
    finding = (Finding.HOLDS if all(held) else Finding.ONE_READING if any(held)
               else Finding.FAILS)
    return finding, ". ".join(parts)


def _decay(seconds: float) -> str:
    return (f"{compact(seconds)} s" if math.isfinite(seconds)
            else f"not halved within {RESPONSE_WINDOW:g} s")


def check_rejection(results, scenarios: ScenarioSet = PAPER):
    parts, holds = [], True
    for scenario in scenarios.disturbed:
        pd = results[scenario]["pd_adrc"].disturbance
        sm = results[scenario]["sm_adrc"].disturbance
        holds = holds and sm.half_decay < pd.half_decay
        parts.append(f"{scenario} {pd.joint}: PD {_decay(pd.half_decay)} (peak {pd.peak:.3g} "
                     f"rad), SM {_decay(sm.half_decay)} (peak {sm.peak:.3g} rad)")
    return _finding(holds), (
        "half-decay time of the disturbance's effect on the error (disturbed minus nominal "
        f"run, first {RESPONSE_WINDOW:g} s after the onset) — " + "; ".join(parts))


def check_startup(results, scenarios: ScenarioSet = PAPER):
    pd = results[scenarios.nominal]["pd_adrc"].startup_peak
    sm = results[scenarios.nominal]["sm_adrc"].startup_peak
    holds = all(s > p for s, p in zip(sm, pd, strict=True))
    return _finding(holds), (
        f"max |e| over the first {STARTUP_WINDOW:g} s of {scenarios.nominal} — " + "; ".join(
            f"{j}: PD {p:.4g} rad, SM {s:.4g} rad" for j, p, s in zip(JOINTS, pd, sm, strict=True)))


def check_hip_torque(results, scenarios: ScenarioSet = PAPER):
    rows = [(s, law, results[s][law].joints["hip"]["iau"], results[s][law].joints["knee"]["iau"])
            for s in scenarios.scenarios for law in LAWS]
    holds = all(hip > knee for _, _, hip, knee in rows)
    return _finding(holds), "IAU (N m s) — " + "; ".join(
        f"{s} {LAW_NAMES[law]}: hip {hip:.4g}, knee {knee:.4g}" for s, law, hip, knee in rows)


CLAIM_CHECKS = {
    "SM-ADRC has lower RMSE than PD-ADRC for both joints in every scenario": check_rmse,
    "SM-ADRC shows less chattering (smoother control) than PD-ADRC": check_chattering,
    "SM-ADRC rejects the step disturbance faster than PD-ADRC": check_rejection,
    "SM-ADRC's startup transient is worse than PD-ADRC's": check_startup,
    "hip torque is larger than knee torque (IAU hip > IAU knee)": check_hip_torque,
}


def verdicts(results, claims, scenarios: ScenarioSet = PAPER) -> list[Verdict]:
    out = []
    for claim in claims:
        check = CLAIM_CHECKS.get(claim)
        if check is None:
            out.append(Verdict(claim, Finding.NOT_ASSESSED, "no check is defined for this claim"))
        else:
            out.append(Verdict(claim, *check(results, scenarios)))
    return out


def printed_inconsistency(tables: dict) -> list[tuple]:
    """(table, law, joint, printed RMSE, printed ISE, RMSE² * 8 s, ratio) for every row."""
    rows = []
    for table, body in tables["tables"].items():
        for law in LAWS:
            for joint in JOINTS:
                cell = body[law][joint]
                implied = cell["rmse"] ** 2 * PAPER_RUN
                rows.append((table, law, joint, cell["rmse"], cell["ise"], implied,
                             cell["ise"] / implied))
    return rows


def identity_deviation(results) -> float:
    """max |RMSE² T - ISE| / ISE over every run and joint of ours (T = N dt of the run)."""
    return max(abs(values["rmse"] ** 2 * run.duration - values["ise"]) / values["ise"]
               for runs in results.values() for run in runs.values()
               for values in run.joints.values())


def range_statement(name: str, profile, limits) -> str:
    """Whether ``profile`` stays within ``limits`` over the paper's 8 s, with the numbers."""
    found = check_limits(profile, limits, PAPER_RUN, RANGE_SAMPLE_PERIOD)
    positions = [f"{v.joint} {'below' if v.limit == 'position_min' else 'above'} "
                 f"{math.degrees(v.bound):.0f} deg for {v.duration:.2f} s (worst "
                 f"{math.degrees(v.worst_value):.1f} deg at t = {v.worst_time:.2f} s)"
                 for v in found if v.limit != "velocity_max"]
    speeds = [f"{v.joint} above {v.bound:g} rad/s for {v.duration:.2f} s (worst "
              f"{abs(v.worst_value):.2f} rad/s at t = {v.worst_time:.2f} s)"
              for v in found if v.limit == "velocity_max"]
    motion = (f"leaves the configured range of motion: {'; '.join(positions)}" if positions
              else "stays within the configured range of motion")
    speed = (f"exceeds the speed limit: {'; '.join(speeds)}" if speeds
             else "stays within the speed limits")
    return f"{name} {motion}; it {speed}."


def latest_disturbance_start(params_files: tuple[Path, ...] = ()) -> float:
    """s, the latest onset of a disturbance among the disturbed scenarios' configurations
    (with ``params_files`` layered on them)."""
    return max(load_scenario(s, params_files=params_files).plant.disturbance.start_time
               for s in NOMINAL_OF)


# -- running and collecting ---------------------------------------------------
def run_name(scenario: str, law: str) -> str:
    return f"{scenario}_{law}"


def run_all(out: Path, duration: float | None, progress=None,
            params_files: tuple[Path, ...] = ()) -> dict[tuple[str, str], Path]:
    """Every run of the study through the graph, ``params_files`` layered on each scenario;
    returns the bag of each (scenario, law)."""
    from exo_bringup.orchestrator import RunRequest, run_graph

    overrides = {"exo_trajectory": {"duration": duration}} if duration else None
    # every scenario is loaded (and so validated) before the first run
    loaded = {s: load_scenario(s, overrides, params_files=params_files)
              for group in RUN_SETS for s in group.scenarios}
    runs = [(s, law) for s in loaded for law in LAWS]
    bags = {}
    for number, (scenario, law) in enumerate(runs, 1):
        name = run_name(scenario, law)
        bag = out / "bags" / name
        if bag.exists():
            shutil.rmtree(bag)
        document = run_graph(RunRequest(loaded[scenario], law, bag=bag,
                                        out=out / "runs" / name))
        write_metrics_json(out / "runs" / name, document)
        if not document["bag_complete"]:
            raise IncompleteBag(f"{name}: the bag is missing samples of the run's "
                                f"{document['samples']}: it holds {document['bag_samples']}")
        bags[(scenario, law)] = bag
        if progress is not None:
            progress(number, len(runs), name, document)
    return bags


def recorded_bags(out: Path) -> dict[tuple[str, str], Path]:
    """The bags of a previous ``exo paper`` in ``out`` (to regenerate its report)."""
    bags = {}
    for scenario in (s for group in RUN_SETS for s in group.scenarios):
        for law in LAWS:
            path = out / "bags" / run_name(scenario, law)
            if not (path / "metadata.yaml").is_file():
                raise NotABag(f"{path}: no bag; run exo paper without --from-bags")
            bags[(scenario, law)] = path
    return bags


def summarise(bags: dict[tuple[str, str], Path]):
    """(results {scenario: {law: RunSummary}}, series {(scenario, law): RunSeries})."""
    series = {key: read_series(path) for key, path in bags.items()}
    results: dict = {}
    for (scenario, law), path in bags.items():
        run, indices = series[(scenario, law)], bag_metrics(path)
        disturbed = None
        if scenario in NOMINAL_OF:
            disturbed = (series[(NOMINAL_OF[scenario], law)].error, run.plant().disturbance)
        results.setdefault(scenario, {})[law] = run_summary(
            indices["joints"], indices["samples"], indices["dt"], run.t, run.error, disturbed)
    return results, series


def stability_reports(series) -> dict[tuple[str, str], stability.StabilityReport]:
    """exo stability of every run: the configuration its bag recorded, linearised along
    its reference over the run's duration (:func:`exo_analysis.stability.analyse`)."""
    return {key: stability.analyse(run.configuration(), run.controller)
            for key, run in series.items()}


def compact(x: float) -> str:
    """A number as the report and the claims' evidence print it: 4 significant digits."""
    return "inf" if math.isinf(x) else f"{x:.4g}"

