"""The batch engine: many closed loops at once, one per leg, equal to the offline engine.

A batch is one scenario and one law run on many legs: what varies is :class:`Leg`, the
plant's model (``exo_plant`` ``model.*``) and the controller's nominal model
(``exo_controller`` ``nominal_model.*``, before the scenario's ``nominal_mismatch.*``).
Every other parameter is the scenario's, and so is the reference (the same for every leg).

The loops are stepped together by the very objects the offline engine and the nodes use
(exo_plant.simulator.PlantSimulator, exo_controller.adrc.AdrcController,
exo_metrics.accumulator.MetricsAccumulator, exo_controller.safety.SafetyMonitor), built
with ``ops`` ARRAY (exo_common.ops): their state holds one array element per leg, and
every equation, written once over floats and arrays alike, runs over the whole batch.
Per sample k, as exo_sim.offline does it (and the graph in lockstep):

1. the plant's sample k: measurement y and the torque applied up to it;
2. the indices take e_k = yd - y and that torque;
3. the safety limits (where the scenario enforces them) latch zero torque, per leg;
4. the controller computes the command (zero on a leg whose fault latched);
5. the plant integrates it, except after the last sample.

What the batch does not do: law switches (a batch runs one law), and raising on
divergence. A leg whose torque or state becomes non-finite has diverged (the offline
engine raises for it); its indices are NaN and ``diverged_time`` says when: the sample
whose torque was not finite, or the sample after the period whose state was not.
"""
from __future__ import annotations

import math
import time as wallclock
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Sequence

import numpy as np

from exo_common.errors import UsageError
from exo_common.ops import ARRAY
from exo_common.stamps import JOINTS
from exo_controller.adrc import CONTROLLER_TYPES, MISMATCHED, AdrcController, mismatched_model
from exo_controller.safety import SafetyMonitor
from exo_metrics.accumulator import INDICES, MetricsAccumulator
from exo_plant.model import MODEL_PARAM_SPECS, ExoskeletonModel, PlantParams
from exo_plant.simulator import PlantSimulator
from exo_trajectory.params import limits_from_params

from .offline import REFERENCE_BLOCK, initial_state, sampled_reference
from .scenario import Scenario, load_scenario

MODEL_FIELDS = tuple(spec.name.removeprefix("model.") for spec in MODEL_PARAM_SPECS)
_NUMERIC_FIELDS = tuple(f for f in MODEL_FIELDS if f != "variant")
# the columns of a batch: every index per joint (JOINT_INDEX), then what a sweep reports
INDEX_COLUMNS = tuple(f"{joint}_{index}" for joint in JOINTS for index in INDICES)
EXTRA_COLUMNS = ("hip_peak_torque", "knee_peak_torque", "hip_saturated_ticks",
                 "knee_saturated_ticks", "diverged_time", "safety_fault_time")
COLUMNS = INDEX_COLUMNS + EXTRA_COLUMNS


@dataclass(frozen=True)
class Leg:
    """What varies across a batch: the plant's model and the controller's nominal one."""

    plant: PlantParams
    nominal: PlantParams

    def overrides(self) -> dict[str, dict[str, object]]:
        """The leg as parameter overrides ({node: {name: value}}), as a params file has it."""
        return {"exo_plant": {f"model.{f}": getattr(self.plant, f) for f in MODEL_FIELDS},
                "exo_controller": {f"nominal_model.{f}": getattr(self.nominal, f)
                                   for f in MODEL_FIELDS}}


def scenario_for_leg(scenario: Scenario, leg: Leg) -> Scenario:
    """``scenario`` (its files and overrides) with ``leg``'s models on top, validated: what
    the offline engine runs for one leg of a batch."""
    overrides = {node: dict(params) for node, params in scenario.overrides.items()}
    for node, params in leg.overrides().items():
        overrides.setdefault(node, {}).update(params)
    return load_scenario(scenario.name, overrides, directory=scenario.files[1].parent.parent,
                         params_files=scenario.files[2:])


@dataclass
class BatchResult:
    """One row per leg: ``columns[name]`` is an array over the legs (COLUMNS).

    ``diverged_time`` is when the loop diverged (NaN: it did not; its indices are then
    NaN); ``safety_fault_time`` the time of the sample its safety fault latched at (NaN:
    none). Peak torque is the largest |u| a sample carries (the torque applied up to it,
    as /joint_states reports it); saturated ticks count the samples whose command the
    controller clamped to its torque limit."""

    scenario: str
    controller: str
    dt: float
    samples: int
    columns: dict[str, np.ndarray]
    wall_time: float

    @property
    def size(self) -> int:
        return len(self.columns[COLUMNS[0]])


def stacked(params: Sequence[PlantParams]) -> SimpleNamespace:
    """The fields of many PlantParams as one array each (what ExoskeletonModel reads with
    ops ARRAY); their ``variant`` must be one."""
    variants = {p.variant for p in params}
    if len(variants) != 1:
        raise UsageError("a batch's legs must share model.variant, got "
                         + ", ".join(sorted(variants)))
    return SimpleNamespace(variant=variants.pop(), **{
        field: np.array([getattr(p, field) for p in params], dtype=float)
        for field in _NUMERIC_FIELDS})


def run_batch(scenario: Scenario, legs: Sequence[Leg], controller_type: str | None = None,
              progress=None) -> BatchResult:
    """Run ``controller_type`` (the scenario's by default) on every leg of ``legs``, for the
    scenario's duration. ``progress(done, total)`` is called once per simulated second
    with the work done so far in legs (all legs advance together)."""
    law = controller_type or scenario.controller.controller_type
    if law not in CONTROLLER_TYPES:
        raise UsageError(f"controller_type: expected one of {', '.join(CONTROLLER_TYPES)}, "
                         f"got {law!r}")
    if not legs:
        raise UsageError("a batch needs at least one leg")
    start = wallclock.perf_counter()
    size = len(legs)
    dt = scenario.plant.dt
    samples, profile, reference, _ = sampled_reference(scenario, scenario.trajectory.duration)
    controller_params = scenario.parameters["exo_controller"]
    mismatch = {name: controller_params[f"nominal_mismatch.{name}"] for name in MISMATCHED}
    nominal = stacked([mismatched_model(leg.nominal, mismatch) for leg in legs])
    controller = AdrcController(scenario.controller.gains, law, nominal, dt, ops=ARRAY)
    config = scenario.plant
    plant = PlantSimulator(ExoskeletonModel(stacked([leg.plant for leg in legs]), ARRAY),
                           dt, config.substeps, config.disturbance, config.actuator,
                           config.friction, config.encoder)
    plant.reset(*initial_state(scenario, profile))
    metrics = MetricsAccumulator(dt, ARRAY)
    safety = SafetyMonitor(*limits_from_params(controller_params))
    loops = _Loops(size, safety.violated if safety.enforce else None)
    report_every = max(1, int(round(1.0 / dt)))

    compute, update, step = controller.compute, metrics.update, plant.step
    ticks = controller.saturated_ticks
    applied = plant.applied
    last = samples - 1
    with np.errstate(all="ignore"):  # a diverged leg's NaN is recorded, not warned about
        for first in range(0, samples, REFERENCE_BLOCK):
            for k, ref in enumerate(reference[first:first + REFERENCE_BLOCK].tolist(), first):
                y1, y2, v1, v2 = plant.measured
                a1, a2 = applied
                update(ref[0] - y1, ref[3] - y2, a1, a2)
                loops.carry(a1, a2)
                before = loops.latch(k * dt, y1, y2, v1, v2, ticks)
                u1, u2 = compute(y1, y2, ref, dt, applied)
                u1, u2 = loops.answer(k * dt, u1, u2, controller.finite_torque, before,
                                      ticks)
                if k < last:
                    step(u1, u2)
                    applied = plant.applied
                    loops.watch_state((k + 1) * dt, plant)
                if progress is not None and k % report_every == 0:
                    progress(size * k // samples, size)
    columns = loops.columns(metrics.result(), ticks)
    if progress is not None:
        progress(size, size)
    return BatchResult(scenario.name, law, dt, samples, columns,
                       wallclock.perf_counter() - start)


class _Loops:
    """Per leg, what the batch keeps beside the cores: the latched safety faults, the
    divergences, the peak torques."""

    def __init__(self, size: int, violated):
        self._violated = violated  # None: the scenario enforces no limits
        self.faulted = np.zeros(size, dtype=bool)
        self.any_faulted = False
        self.fault_time = np.full(size, math.nan)
        self.diverged = np.zeros(size, dtype=bool)
        self.diverged_time = np.full(size, math.nan)
        self.peak = [np.zeros(size), np.zeros(size)]

    def carry(self, a1, a2) -> None:
        """The torque sample k carries, for the peaks."""
        peak = self.peak
        peak[0] = np.maximum(peak[0], abs(a1))
        peak[1] = np.maximum(peak[1], abs(a2))

    def latch(self, t: float, y1, y2, v1, v2, ticks):
        """Latch the faults of the legs whose sample leaves a limit; the saturation counts
        before the controller computes, when a fault has latched (its clamps then do not
        count, as the offline engine does not compute for it), else None."""
        if self._violated is not None:
            newly = self._violated(y1, y2, v1, v2) & ~self.faulted
            if newly.any():
                self.fault_time[newly] = t
                self.faulted |= newly
                self.any_faulted = True
        return (ticks[0], ticks[1]) if self.any_faulted else None

    def answer(self, t: float, u1, u2, finite, before, ticks):
        """The command (u1, u2) clamped, ``finite`` which legs' torque was finite before
        the clamp: zero on a faulted leg; a leg that is not faulted and whose torque was
        not finite has diverged at ``t`` (where the offline engine raises), and gets zero
        from then on (nothing non-finite reaches the integrator)."""
        bad = ~(finite & np.isfinite(u1 + u2))
        if before is not None:
            faulted = self.faulted
            ticks[0] = np.where(faulted, before[0], ticks[0])
            ticks[1] = np.where(faulted, before[1], ticks[1])
            u1, u2 = np.where(faulted, 0.0, u1), np.where(faulted, 0.0, u2)
            bad &= ~faulted
        self._diverge(t, bad)
        if self.diverged.any():
            u1, u2 = np.where(self.diverged, 0.0, u1), np.where(self.diverged, 0.0, u2)
        return u1, u2

    def watch_state(self, t: float, plant: PlantSimulator) -> None:
        self._diverge(t, ~np.isfinite(plant.q1 + plant.q2 + plant.dq1 + plant.dq2))

    def _diverge(self, t: float, bad) -> None:
        newly = bad & ~self.diverged
        if newly.any():
            self.diverged_time[newly] = t
            self.diverged |= newly

    def columns(self, indices: dict, ticks) -> dict[str, np.ndarray]:
        size = len(self.faulted)
        columns = {}
        for j, joint in enumerate(JOINTS):
            for index in INDICES:
                columns[f"{joint}_{index}"] = np.broadcast_to(
                    np.asarray(indices[joint][index], dtype=float), size).copy()
            columns[f"{joint}_peak_torque"] = self.peak[j]
            columns[f"{joint}_saturated_ticks"] = np.broadcast_to(
                np.asarray(ticks[j], dtype=float), size).copy()
        for name in (*INDEX_COLUMNS, "hip_peak_torque", "knee_peak_torque",
                     "hip_saturated_ticks", "knee_saturated_ticks"):
            columns[name][self.diverged] = math.nan
        columns["diverged_time"] = self.diverged_time
        columns["safety_fault_time"] = self.fault_time
        return columns
