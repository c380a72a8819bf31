"""One trial of ``exo tune``: the population every trial runs and a set of gains scored
on it (the objectives and the constraints exo_population.tune's module docstring
describes). Also what ``exo paper``'s population section evaluates (exo_population.
comparison)."""
from __future__ import annotations

import hashlib
import math
import time as wallclock
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from exo_analysis.stability import SURVEY_EVERY, UNSTABLE, NotLinearisable, analyse
from exo_common.stamps import JOINTS
from exo_plant.model import PlantParams
from exo_sim.batch import MODEL_FIELDS, Leg, run_batch
from exo_sim.scenario import Scenario

from .sweep import ScenarioRecipe

STABILITY_EVERY = SURVEY_EVERY  # s between analysed times of each trial's stability check
PERCENTILE = 95.0
# a drive's peak within this share of its limit counts as having reached it (a clamped
# torque equals the limit to the last bit)
TORQUE_TOLERANCE = 1e-9
CLAMP_TIME = 0.1  # s a command may sit at the limit (p95 over the patients): the start-up
CONSTRAINTS = ("torque", "diverged", "stability")


# -- the population -------------------------------------------------------------------
@dataclass(frozen=True)
class Population:
    """The patients every trial runs: their ids and legs, and how they were drawn."""

    ids: tuple[str, ...]
    legs: tuple[Leg, ...]
    size: int
    seed: int

    @classmethod
    def sample(cls, size: int, seed: int) -> "Population":
        """``size`` patients of :func:`exo_sim.patients.sample_population` from ``seed``."""
        from exo_sim.patients import sample_population

        patients = sample_population(size, seed)
        return cls(tuple(p.id for p in patients), tuple(p.leg for p in patients), size, seed)

    def digest(self) -> str:
        """SHA-256 of the legs: a changed sampler is another population."""
        return hashlib.sha256(repr((self.ids, self.legs)).encode("utf-8")).hexdigest()


def nominal_leg(scenario: Scenario) -> Leg:
    """The scenario's own leg: its plant's model and the controller's nominal model."""
    plant, controller = scenario.parameters["exo_plant"], scenario.parameters["exo_controller"]
    return Leg(PlantParams(**{f: plant[f"model.{f}"] for f in MODEL_FIELDS}),
               PlantParams(**{f: controller[f"nominal_model.{f}"] for f in MODEL_FIELDS}))


def torque_limits(scenario: Scenario) -> tuple[float, float]:
    """Per joint, the torque the drive can deliver: the smaller of the controller's
    ``torque_limit`` and the plant's ``actuator.torque_limit`` (0: no such stage)."""
    actuator = scenario.parameters["exo_plant"]["actuator.torque_limit"]
    return tuple(min(c, a) if a > 0.0 else c for c, a in
                 zip(scenario.controller.gains.torque_limit, actuator, strict=True))


# -- one trial's evaluation -----------------------------------------------------------
@dataclass(frozen=True)
class TrialTask:
    """What one evaluation needs, picklable for a Dask worker: the law, the scenario with
    the gains on top (as a recipe: no file crosses), the legs (the scenario's own first,
    then the population's) and the spacing of the stability check."""

    law: str
    recipe: ScenarioRecipe
    ids: tuple[str, ...]
    legs: tuple[Leg, ...]
    every: float


def _percentile(values: np.ndarray) -> float:
    """The 95th percentile (numpy's linear interpolation) with +inf (a diverged patient)
    larger than every finite value: +inf exactly when the interpolation puts a weight
    > 0 on a +inf element. (numpy's own gives NaN for ``[1.0] * 20 + [inf]``: inf * 0.)"""
    ordered = np.sort(np.asarray(values, dtype=float))
    position = Fraction(PERCENTILE) / 100 * (len(ordered) - 1)  # exact: no round-off
    low, high = math.floor(position), math.ceil(position)
    if np.isposinf(ordered[high]):  # high > low: its weight is > 0; else it is the value
        return math.inf
    # the two elements interpolated are finite: numpy's figure, the +inf elsewhere kept
    # finite so that no inf * 0 arises (a round-off weight on them is the exact value's)
    value = float(np.percentile(np.where(np.isposinf(ordered), np.finfo(float).max,
                                         ordered), PERCENTILE))
    return value if value <= ordered[high] else float(ordered[low])


def evaluate(task: TrialTask) -> dict:
    """Run the legs and the stability check; every figure a trial records (JSON types)."""
    start = wallclock.perf_counter()
    scenario = task.recipe.load()
    batch = run_batch(scenario, task.legs, task.law)
    columns = batch.columns
    ran = wallclock.perf_counter()
    worse = np.maximum(columns["hip_rmse"], columns["knee_rmse"])
    tv_u = columns["hip_tv_u"] + columns["knee_tv_u"]
    # a diverged leg's figures are NaN (and its diverged_time set, where known): it counts
    # as +inf in every objective and constraint, never NaN (optuna refuses a NaN, and
    # _percentile orders +inf, not NaN)
    diverged = ~np.isfinite(worse) | np.isfinite(columns["diverged_time"])
    faulted = np.isfinite(columns["safety_fault_time"]) & ~diverged
    worse, tv_u = np.where(diverged, math.inf, worse), np.where(diverged, math.inf, tv_u)
    people = slice(1, None)  # the population; row 0 is the scenario's own leg
    ids = np.array(task.ids[1:])

    def worst(values):  # (the largest finite value, its joint and patient)
        values = np.where(np.isfinite(values), values, 0.0)
        joint, patient = np.unravel_index(int(np.argmax(values)), values.shape)
        return float(values[joint, patient]), f"{JOINTS[joint]}, {ids[patient]}"

    ratios = np.stack([columns[f"{joint}_peak_torque"][people] / limit for joint, limit
                       in zip(JOINTS, torque_limits(scenario), strict=True)])
    ticks = np.stack([columns[f"{joint}_saturated_ticks"][people] for joint in JOINTS])
    ratio, ratio_where = worst(ratios)
    clamped, clamped_where = worst(ticks * batch.dt)
    reached = (ratios >= 1.0 - TORQUE_TOLERANCE).any(axis=0)
    clamped_time = np.where(reached | diverged[people], math.inf,
                            np.max(ticks, axis=0) * batch.dt)
    result = {
        "rmse_p95": _percentile(worse[people]), "tv_u_p95": _percentile(tv_u[people]),
        "rmse_median": float(np.median(worse[people])),
        "rmse_worst": float(np.max(worse[people])),
        "tv_u_median": float(np.median(tv_u[people])),
        "torque_ratio": ratio, "torque_where": ratio_where,
        "clamped_p95": _percentile(clamped_time), "clamped_worst": clamped,
        "clamped_where": clamped_where, "limit_reached": ids[reached].tolist(),
        "diverged": ids[diverged[people]].tolist(), "faulted": ids[faulted[people]].tolist(),
        "nominal_failed": ("diverged" if diverged[0] else
                           "latched a safety fault" if faulted[0] else None),
        "nominal": {name: float(columns[name][0]) for name in
                    ("hip_rmse", "knee_rmse", "hip_tv_u", "knee_tv_u", "hip_peak_torque",
                     "knee_peak_torque")},
    }
    try:
        report = analyse(scenario, task.law, task.every)
        radius, at, hz = report.largest
        result.update(radius=radius, radius_time=at, radius_hz=hz,
                      unstable_intervals=len(report.intervals), stability_error=None)
    except NotLinearisable as err:
        result.update(radius=math.inf, radius_time=math.nan, radius_hz=math.nan,
                      unstable_intervals=0, stability_error=str(err))
    end = wallclock.perf_counter()
    result["seconds"] = {"batch": ran - start, "stability": end - ran}
    return result


def refused(reason: str) -> dict:
    """The evaluation of gains the scenario refuses (nothing ran)."""
    return {"rmse_p95": math.inf, "tv_u_p95": math.inf, "refused": reason}


def nominal_failed(evaluation: dict) -> str | None:
    """How the scenario's own leg failed (``diverged``, ``latched a safety fault``), or
    None. (An evaluation stored before it was recorded: diverged where its indices are
    not finite.)"""
    if "nominal_failed" in evaluation:
        return evaluation["nominal_failed"]
    nominal = evaluation["nominal"]
    return None if all(math.isfinite(nominal[f"{joint}_rmse"]) for joint in JOINTS) \
        else "diverged"


def constraints(evaluation: dict) -> dict[str, float]:
    """The constraint values (feasible at <= 0) of an evaluation; ``diverged`` counts the
    patients that diverged or faulted and the scenario's own leg if it did (its best.yaml
    would fail ``exo offline``)."""
    if "refused" in evaluation:
        return {name: math.inf for name in CONSTRAINTS}
    return {"torque": evaluation["clamped_p95"] - CLAMP_TIME,
            "diverged": float(len(evaluation["diverged"]) + len(evaluation["faulted"])
                              + (nominal_failed(evaluation) is not None)),
            "stability": evaluation["radius"] - UNSTABLE}


def _patients(ids: list[str], shown: int = 5) -> str:
    """``3 patients (p000001, p000004, p000007)``, the first ``shown`` ids named."""
    more = ", ..." if len(ids) > shown else ""
    return (f"{len(ids)} patient{'s' * (len(ids) != 1)} "
            f"({', '.join(ids[:shown])}{more})")


def reasons(evaluation: dict) -> list[str]:
    """Why an evaluation is infeasible, one clause per violated constraint ([]: feasible)."""
    if "refused" in evaluation:
        return [f"refused: {evaluation['refused']}"]
    values, found = constraints(evaluation), []
    if values["torque"] > 0.0:
        reached, e = evaluation["limit_reached"], evaluation
        p95 = (f"for {e['clamped_p95']:.3g} s" if math.isfinite(e["clamped_p95"]) else
               "throughout")
        found.append(f"torque: the command sat at the limit {p95} (p95; {CLAMP_TIME:g} s "
                     f"allowed), at most {e['clamped_worst']:.3g} s ({e['clamped_where']})"
                     + (f"; the delivered torque reached it for {_patients(reached)}"
                        if reached else "")
                     + ("; a diverged patient counts as at it throughout"
                        if e["diverged"] else ""))
    if (failed := nominal_failed(evaluation)) is not None:
        found.append(f"diverged: the scenario's own leg {failed}")
    for key, what in (("diverged", "diverged"), ("faulted", "safety fault")):
        if evaluation[key]:
            found.append(f"{what}: {_patients(evaluation[key])}")
    if evaluation["stability_error"]:
        found.append(f"stability: {evaluation['stability_error']}")
    elif values["stability"] > 0.0:
        count = evaluation["unstable_intervals"]
        found.append(f"stability: unstable on {count} interval{'s' * (count != 1)}, "
                     f"largest |z| {evaluation['radius']:.5f} at "
                     f"{evaluation['radius_time']:.3f} s ({evaluation['radius_hz']:.1f} Hz)")
    return found


