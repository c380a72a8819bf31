"""The interpretation study (``exo paper --study``): what the paper leaves open, swept.

The paper gives no b0, no ESO discretisation, no initial state, a disturbance
"0.5 kg" acting as a torque, and a model with two likely typos. Every
combination of the choices below runs the three paper scenarios with both
laws on the offline engine (the same numbers as the graph in lockstep); each
combination is scored by how many of the paper's claims hold and which of its
printed table cells it matches within a factor of two, and each gets the ``exo
stability`` verdict of both laws on the nominal scenario.
"""
from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from exo_common.errors import Diverged
from exo_plant.model import ExoskeletonModel, PlantParams
from exo_sim.offline import run_offline
from exo_sim.scenario import load_scenario
from exo_trajectory.profiles import CgaPaper

from . import plots, stability
from .paper import (
    JOINTS,
    LAW_NAMES,
    LAWS,
    NOMINAL_OF,
    PAPER,
    PAPER_MATCH,
    PAPER_SCENARIOS,
    TABLE_INDICES,
    Finding,
    load_paper_tables,
    run_summary,
    verdicts,
)
from .report import describe_gains, describe_stability

# the project's study, when exo paper --study runs in the checkout
DOCUMENT = Path("docs") / "reproduction.md"
TOP = 3  # best-ranked combinations whose matched cells the document names
# the study's analysed times are stability.SURVEY_EVERY apart, which halves the sweep's
# analysis time; the paper-match combination's statement and figure use exo stability's
# own spacing (stability.DEFAULT_EVERY)
# beside the document: where exo stability --scenario paper_match_nominal --controller
# pd_adrc --out figures/paper_match_nominal_pd_adrc draws the same figure
FIGURE = Path("figures") / "paper_match_nominal_pd_adrc" / "stability.png"

B0_CHOICES = ("1/M_ii(q0)", "(M^-1)_ii(q0)", "inertia")
MODELS = ("paper", "textbook")
STARTS = ("reference position at rest", "on the reference", "hanging at rest")
DISCRETIZATIONS = ("zoh", "euler")
DISTURBANCES = ("0.5 N m step", "0.5 kg payload")
FACTORS = (("b0", B0_CHOICES), ("model", MODELS), ("start", STARTS),
           ("ESO discretisation", DISCRETIZATIONS), ("disturbance", DISTURBANCES))


@dataclass(frozen=True)
class Choice:
    b0: str
    model: str
    start: str
    discretization: str
    disturbance: str

    def levels(self) -> tuple[str, ...]:
        return (self.b0, self.model, self.start, self.discretization, self.disturbance)


def overrides(choice: Choice, disturbed: bool) -> dict:
    """Parameter overrides that realise ``choice`` (on top of the scenario's files)."""
    reference = CgaPaper().sample(0.0)
    q0 = (reference[0], reference[3])
    model = ExoskeletonModel(PlantParams(variant=choice.model))
    m11, m12, m22 = model.inertia(q0[1])
    det = m11 * m22 - m12 * m12
    b0 = {"1/M_ii(q0)": [1.0 / m11, 1.0 / m22], "(M^-1)_ii(q0)": [m22 / det, m11 / det],
          "inertia": [1.0, 1.0]}[choice.b0]
    position, velocity = {
        "reference position at rest": (list(q0), [0.0, 0.0]),
        "on the reference": (list(q0), [reference[1], reference[4]]),
        "hanging at rest": ([0.0, 0.0], [0.0, 0.0]),
    }[choice.start]
    plant = {"model.variant": choice.model, "initial_state": "explicit",
             "initial_position": position, "initial_velocity": velocity}
    if disturbed:
        plant["disturbance.type"] = ("step_torque" if choice.disturbance == "0.5 N m step"
                                     else "payload")
    controller = {"b0_mode": "inertia" if choice.b0 == "inertia" else "scalar", "b0": b0,
                  "eso.discretization": choice.discretization,
                  "nominal_model.variant": choice.model}
    return {"exo_plant": plant, "exo_controller": controller}


@dataclass(frozen=True)
class StabilityVerdict:
    """exo stability of one law on the nominal scenario with a combination."""

    stable: bool | None  # None: no linearisation
    largest: float       # largest |z| along the reference (nan without a linearisation)
    frequency_hz: float  # of its mode
    note: str = ""       # why there is no linearisation

    @classmethod
    def of(cls, report: stability.StabilityReport) -> "StabilityVerdict":
        radius, _, frequency = report.largest
        return cls(report.stable, radius, frequency)

    def cell(self) -> str:
        if self.stable is None:
            return "not linearisable"
        if self.stable:
            return f"stable ({self.largest:.5f})"
        return f"**UNSTABLE** ({self.largest:.5f}, {self.frequency_hz:.1f} Hz)"


@dataclass
class Outcome:
    choice: Choice
    results: dict | None          # {scenario: {law: RunSummary}}, None if a run diverged
    saturated: int                # saturated samples over all runs
    claims: list                  # verdicts
    ratios: dict                  # {(table, law, joint, index): ours / printed}, 48 cells
    note: str = ""
    stability: dict = field(default_factory=dict)  # {law: StabilityVerdict}

    def matched(self) -> list[tuple]:
        """The printed cells ours match within a factor of 2."""
        return [cell for cell, ratio in self.ratios.items() if 0.5 <= ratio <= 2.0]

    @property
    def cells_within_2x(self) -> int:
        return len(self.matched())

    @property
    def rmse_within_2x(self) -> int:
        return sum(1 for cell in self.matched() if cell[3] == "rmse")

    @property
    def median_log_ratio(self) -> float:
        """median |log10(ours / printed)| over the cells; inf if it diverged."""
        if not self.ratios:
            return math.inf
        return float(np.median(np.abs(np.log10(list(self.ratios.values())))))


def cell_ratios(results: dict, tables: dict) -> dict[tuple, float]:
    """ours / printed for every cell (table, law, joint, index) of Tables II-IV."""
    return {(key, law, joint, index): (results[scenario][law].joints[joint][index]
                                       / tables["tables"][key][law][joint][index])
            for scenario, key in PAPER_SCENARIOS.items() for law in LAWS for joint in JOINTS
            for index in TABLE_INDICES}


def stability_of(choice: Choice, duration: float | None = None,
                 params_files: tuple[Path, ...] = (), cache: dict | None = None,
                 every: float = stability.SURVEY_EVERY) -> dict[str, StabilityVerdict]:
    """exo stability of both laws on the nominal paper-match scenario with ``choice``.

    The nominal scenario only: the disturbance reading does not act there, so both readings
    share the verdict (write_study checks the disturbed scenarios of the paper-match
    combination against it). Nor does the initial state: the loop is linearised on the
    reference. So ``cache`` holds one verdict per b0, model, discretisation and law."""
    cache = cache if cache is not None else {}
    scenario = None
    by_law = {}
    for law in LAWS:
        key = (choice.b0, choice.model, choice.discretization, law)
        if key not in cache:
            if scenario is None:
                scenario = load_scenario(PAPER_MATCH.nominal, overrides(choice, False),
                                         params_files=params_files)
            try:
                cache[key] = StabilityVerdict.of(
                    stability.analyse(scenario, law, every, duration))
            except stability.NotLinearisable as err:
                cache[key] = StabilityVerdict(None, math.nan, math.nan, str(err))
        by_law[law] = cache[key]
    return by_law


def disturbed_agreement(choice: Choice, nominal: dict[str, StabilityVerdict],
                        duration: float | None, params_files: tuple[Path, ...]
                        ) -> tuple[bool, float]:
    """Whether the disturbed paper-match scenarios, under either disturbance reading, get
    the ``nominal`` verdicts of ``choice``; and the largest |z| difference from them."""
    same, difference = True, 0.0
    for reading in DISTURBANCES:
        levels = Choice(choice.b0, choice.model, choice.start, choice.discretization, reading)
        for name in PAPER_MATCH.disturbed:
            scenario = load_scenario(name, overrides(levels, True), params_files=params_files)
            for law in LAWS:
                verdict = StabilityVerdict.of(
                    stability.analyse(scenario, law, stability.SURVEY_EVERY, duration))
                same = same and verdict.stable == nominal[law].stable
                difference = max(difference, abs(verdict.largest - nominal[law].largest))
    return same, difference


def evaluate(choice: Choice, tables: dict, duration: float | None = None,
             nominal_cache: dict | None = None,
             params_files: tuple[Path, ...] = (), stability_cache: dict | None = None
             ) -> Outcome:
    """Run the six paper runs for ``choice`` (``params_files`` layered on each scenario,
    the choice on top), score them and analyse the nominal loop's stability."""
    cache = nominal_cache if nominal_cache is not None else {}
    stable = stability_of(choice, duration, params_files, stability_cache)
    runs, saturated = {}, 0
    try:
        # on the paper-matching controller's gains, kept under the paper scenarios' names
        for scenario, match in zip(PAPER.scenarios, PAPER_MATCH.scenarios, strict=True):
            disturbed = scenario in NOMINAL_OF
            loaded = load_scenario(match, overrides(choice, disturbed),
                                   params_files=params_files)
            for law in LAWS:
                key = (choice.b0, choice.model, choice.start, choice.discretization, law)
                if not disturbed and key in cache:
                    result = cache[key]
                else:
                    result = run_offline(loaded, law, duration, trace=True)
                    if not disturbed:
                        cache[key] = result
                runs[(scenario, law)] = (result, loaded.plant.disturbance)
                saturated += sum(result.saturated_ticks)
    except Diverged as err:  # the observer's state or the plant's
        return Outcome(choice, None, saturated, [], {}, f"diverged: {err}", stable)
    results = {}
    for (scenario, law), (result, disturbance) in runs.items():
        disturbed = None
        if scenario in NOMINAL_OF:
            disturbed = (runs[(NOMINAL_OF[scenario], law)][0].errors, disturbance)
        results.setdefault(scenario, {})[law] = run_summary(
            result.joints, result.samples, result.dt, np.arange(result.samples) * result.dt,
            result.errors, disturbed)
    return Outcome(choice, results, saturated, verdicts(results, tables["claims"]),
                   cell_ratios(results, tables), stability=stable)


def all_choices() -> list[Choice]:
    return [Choice(*levels) for levels in itertools.product(*(v for _, v in FACTORS))]


def sweep(choices: list[Choice], duration: float | None = None,
          progress=None, params_files: tuple[Path, ...] = ()) -> list[Outcome]:
    tables = load_paper_tables()
    cache: dict = {}
    stability_cache: dict = {}
    outcomes = []
    started = time.perf_counter()
    for number, choice in enumerate(choices, 1):
        outcomes.append(evaluate(choice, tables, duration, cache, params_files,
                                 stability_cache))
        if progress is not None and (number % 12 == 0 or number == len(choices)):
            progress(f"[{number:2d}/{len(choices)}] combinations run "
                     f"({time.perf_counter() - started:.0f} s)")
    return outcomes


def paper_match_choice() -> Choice | None:
    """The combination the paper_match_* scenarios make (the study's paper-matching
    choice), or None if it is none of them."""
    scenario = load_scenario(PAPER_MATCH.disturbed[0])
    plant, controller = scenario.plant, scenario.controller
    variant = plant.model.params.variant
    if controller.nominal_model.variant != variant or plant.initial_state != "reference":
        return None
    gains = controller.gains
    expected = overrides(Choice("1/M_ii(q0)", variant, STARTS[0], "zoh", DISTURBANCES[0]),
                         False)["exo_controller"]["b0"]
    inverse = overrides(Choice("(M^-1)_ii(q0)", variant, STARTS[0], "zoh", DISTURBANCES[0]),
                        False)["exo_controller"]["b0"]
    if gains.b0_mode == "inertia":
        b0 = "inertia"
    elif all(abs(a - b) < 1e-5 * b for a, b in zip(gains.b0, expected, strict=True)):
        b0 = "1/M_ii(q0)"
    elif all(abs(a - b) < 1e-5 * b for a, b in zip(gains.b0, inverse, strict=True)):
        b0 = "(M^-1)_ii(q0)"
    else:
        return None
    disturbance = {"step_torque": DISTURBANCES[0], "payload": DISTURBANCES[1]}.get(
        plant.disturbance.type)
    if disturbance is None or plant.disturbance.magnitude != 0.5:
        return None
    return Choice(b0, variant, STARTS[0], gains.eso_discretization, disturbance)


def _count(outcome: Outcome, finding: Finding) -> int:
    return sum(1 for v in outcome.claims if v.finding is finding)


def _share(group: list[Outcome], claim: int) -> str:
    """How often claim number ``claim`` holds in ``group`` (and on one reading only)."""
    full = np.mean([o.claims[claim].finding is Finding.HOLDS for o in group])
    partly = np.mean([o.claims[claim].finding is Finding.ONE_READING for o in group])
    return f"{full:.0%}" + (f" (+{partly:.0%} on one reading)" if partly else "")


def _which(outcome: Outcome) -> str:
    held = [f"{i + 1}" if v.finding is Finding.HOLDS else f"{i + 1} (one reading)"
            for i, v in enumerate(outcome.claims)
            if v.finding in (Finding.HOLDS, Finding.ONE_READING)]
    return ", ".join(held) or "none"


def rank(outcomes: list[Outcome]) -> list[Outcome]:
    """Most claims reproduced first (fully, then on one reading), then most printed cells
    within 2x, then closest."""
    return sorted(outcomes, key=lambda o: (-_count(o, Finding.HOLDS),
                                           -_count(o, Finding.ONE_READING),
                                           -o.cells_within_2x, o.median_log_ratio))


def _cells_table(ranked: list[Outcome], default: Choice | None, tables: dict) -> list[str]:
    """Per printed cell: how many combinations match it, and whether the default and the
    best-ranked ones are among them."""
    marked = [("D", default)] if default is not None else []
    marked += [(f"#{n}", o.choice) for n, o in enumerate(ranked[:TOP], 1)]
    matched = {o.choice: set(o.matched()) for o in ranked}
    lines = ["## Which printed cells are matched", "",
             f"Per printed cell of Tables II-IV (its value, then how many of the {len(ranked)} "
             "combinations that ran are within a factor of 2 of it). Then who among them: "
             f"D = the paper-matching choice of the paper_match_* scenarios, #1-#{TOP} = "
             "the best-ranked "
             "combinations above.", "",
             "| table | controller | joint | " + " | ".join(i.upper() for i in TABLE_INDICES)
             + " |", "|---|---|---|" + "---|" * len(TABLE_INDICES)]
    for key in PAPER_SCENARIOS.values():
        for law in LAWS:
            for joint in JOINTS:
                cells = []
                for index in TABLE_INDICES:
                    cell = (key, law, joint, index)
                    who = " ".join(tag for tag, choice in marked
                                   if cell in matched.get(choice, ()))
                    count = sum(1 for o in ranked if cell in matched[o.choice])
                    cells.append(f"{tables['tables'][key][law][joint][index]:g}: "
                                 f"{count}/{len(ranked)}" + (f" · {who}" if who else ""))
                lines.append(f"| {key.split('_')[0]} | {LAW_NAMES[law]} | {joint} | "
                             + " | ".join(cells) + " |")
    return lines + [""]


def _stable_share(group: list[Outcome], law: str) -> str:
    """How often ``law`` passes exo stability in ``group``, of those with a linearisation."""
    analysed = [o.stability[law].stable for o in group if o.stability[law].stable is not None]
    return f"{np.mean(analysed):.0%}" if analysed else "no linearisation"


def _paper_match_stability(path: Path, outcomes: list[Outcome], choice: Choice | None,
                           duration: float | None, params_files: tuple[Path, ...]
                           ) -> list[str]:
    """The paper-match combination's stability in full (exo stability's own spacing),
    its figure beside the document at FIGURE, the check of its disturbed scenarios, and
    the defaults' verdicts; as document lines."""
    scenario = load_scenario(PAPER_MATCH.nominal, params_files=params_files)
    reports = {law: stability.analyse(scenario, law, duration=duration) for law in LAWS}
    unstable = [LAW_NAMES[law] for law in LAWS if not reports[law].stable]
    figure = plots.spectral_radius(reports[LAWS[0]], path.parent / FIGURE)
    lines = ["## The paper-matching configuration's stability", ""]
    lines += [f"- `exo stability --scenario {PAPER_MATCH.nominal} --controller {law}`"
              + (" (with the --params-file)" if params_files else "")
              + f": {describe_stability(reports[law])}." for law in LAWS]
    lines += ["", f"![exo stability, {PAPER_MATCH.nominal}, {LAW_NAMES[LAWS[0]]}]"
              f"({figure.relative_to(path.parent).as_posix()})", ""]
    own = next((o for o in outcomes if o.choice == choice), None)
    if own is not None:
        same, difference = disturbed_agreement(choice, own.stability, duration,
                                               params_files)
        lines += [f"On {', '.join(f'`{s}`' for s in PAPER_MATCH.disturbed)}, under either "
                  "disturbance reading, the verdicts are "
                  + ("the same as" if same else "**not** the same as")
                  + f" on `{PAPER_MATCH.nominal}`, and the largest |z| differs from its "
                  f"by at most {difference:.2g} (every {stability.SURVEY_EVERY * 1e3:g} ms).", ""]
    defaults = load_scenario(PAPER.nominal, params_files=params_files)
    verdicts_of_defaults = "; ".join(
        f"{LAW_NAMES[law]} " + describe_stability(stability.analyse(defaults, law,
                                                                    duration=duration))
        for law in LAWS)
    if unstable:
        lines += ["The paper says its oscillations are \"not due to unstable characteristics "
                  f"of controllers\". With this configuration the frozen loop of "
                  f"{' and '.join(unstable)} is unstable in windows (the figure), so it "
                  "reproduces the paper but is not one to run on a leg.", ""]
    lines += [f"`config/exo_defaults.yaml` holds {describe_gains(defaults.controller.gains)}. "
              f"On `{PAPER.nominal}`: {verdicts_of_defaults}. How they were chosen, and why "
              "scalar b0 is unstable: docs/findings.md and docs/stability.md.", ""]
    return lines


def write_study(path: Path, outcomes: list[Outcome], duration: float | None = None,
                params_files: tuple[Path, ...] = ()) -> Path:
    """The study's document at ``path`` from the sweep's ``outcomes`` (run with
    ``params_files`` layered on each scenario)."""
    tables = load_paper_tables()
    claims = tables["claims"]
    cells = len(PAPER_SCENARIOS) * len(LAWS) * len(JOINTS) * len(TABLE_INDICES)
    rmse_cells = cells // len(TABLE_INDICES)
    ok = [o for o in outcomes if o.results is not None]
    seconds = duration or load_scenario(PAPER.nominal,
                                        params_files=params_files).trajectory.duration
    layered = ("; each scenario with " + ", then ".join(f"`{p}`" for p in params_files)
               + " (--params-file) layered on it" if params_files else "")
    match = load_scenario(PAPER_MATCH.nominal, params_files=params_files)
    lines = ["# Interpretation study", "",
             "Generated by `exo paper --study` (offline engine, identical to the graph in "
             f"lockstep): {len(outcomes)} combinations x {len(PAPER_SCENARIOS)} paper "
             f"scenarios x {len(LAWS)} laws, {seconds:g} s each{layered}.", "",
             "Every run has the controller gains of the `paper_match_*` scenarios (the "
             f"paper's wc and SM-ADRC gains): {describe_gains(match.controller.gains)} "
             "([hip/knee]); a combination sets b0, the model and the ESO discretisation on "
             "top.", "",
             "The paper leaves open:", "",
             "- **b0**, never given: scalar b0_i = 1/M_ii(q0) or (M^-1)_ii(q0) at the "
             "reference's start q0, or the `inertia` mode u = M_hat(q) (u0 - z3);",
             "- **the model**: Eq. 3-5 as printed (`paper`) or with the two likely typos "
             "fixed (`textbook`), for plant and nominal model alike;",
             "- **the initial state**: on the reference position at rest (SPEC), on the "
             "reference with its velocity, or hanging at rest (q = 0);",
             "- **the ESO discretisation**: exact-ZOH current observer or forward Euler;",
             "- **the disturbance \"0.5 kg\"**: a 0.5 N m step torque or a 0.5 kg payload "
             "at the link's end.", "",
             f"Score of a combination: how many of the paper's {len(claims)} claims hold "
             "(computed as in report.md; the chattering claim is read on the tracking error "
             "and on the torque, and may hold on one reading only), how many of the "
             f"{cells} printed cells of Tables II-IV (RMSE, IAE, ISE, IAU) ours match within "
             f"a factor of 2, of which RMSE ({rmse_cells} cells), and the median "
             "|log10(ours / paper)|.", "",
             "Stability of a combination: the `exo stability` verdict (docs/stability.md) "
             "of PD-ADRC and of SM-ADRC (its equivalent linear part on the sliding "
             "surface, (|yd''| + K) s / phi) on `paper_match_nominal` with the "
             "combination's parameters, every "
             f"{stability.SURVEY_EVERY * 1e3:g} ms along the reference (exo stability's default "
             f"is {stability.DEFAULT_EVERY * 1e3:g} ms), with the largest |z| and, when "
             "unstable, the frequency of that mode. The nominal scenario only: the "
             "disturbance reading does not act there, and the initial state does not "
             "enter (the loop is linearised on the reference); the paper-match "
             "combination's disturbed scenarios are checked against it below.", ""]
    lines += ["## Each choice, averaged over all the others", "",
              f"| factor | choice | claims held (of {len(claims)}) | cells within 2x "
              f"(of {cells}) | RMSE within 2x (of {rmse_cells}) | median abs log10 ratio | "
              + " | ".join(f"claim {i + 1} holds" for i in range(len(claims)))
              + " | " + " | ".join(f"{LAW_NAMES[law]} stable (of those with a linearisation)"
                                   for law in LAWS) + " |",
              "|---|---|---:|---:|---:|---:|" + "---:|" * (len(claims) + len(LAWS))]
    for f, (factor, levels) in enumerate(FACTORS):
        for level in levels:
            group = [o for o in ok if o.choice.levels()[f] == level]
            if not group:
                continue
            held = np.mean([_count(o, Finding.HOLDS) for o in group])
            within = np.mean([o.cells_within_2x for o in group])
            rmse = np.mean([o.rmse_within_2x for o in group])
            med = np.median([o.median_log_ratio for o in group])
            lines.append(f"| {factor} | {level} | {held:.2f} | {within:.1f} | {rmse:.1f} | "
                         f"{med:.2f} | "
                         + " | ".join(_share(group, i) for i in range(len(claims))) + " | "
                         + " | ".join(_stable_share(group, law) for law in LAWS) + " |")
    lines += ["", "Claims: " + "; ".join(f"({i + 1}) {c}" for i, c in enumerate(claims)) + ".",
              ""]
    lines += ["## The combinations, best first", "",
              "Ranked by claims held, then held on one reading, then cells within 2x, then "
              "median ratio. Saturated = samples at the 500 N m torque limit over the six "
              "runs.", "",
              "| rank | b0 | model | start | ESO | disturbance | claims held | which | "
              "cells within 2x | RMSE within 2x | median abs log10 ratio | saturated | "
              + " | ".join(f"{LAW_NAMES[law]} stability (largest \\|z\\|)" for law in LAWS)
              + " |", "|---:|---|---|---|---|---|---:|---|---:|---:|---:|---:|"
              + "---|" * len(LAWS)]
    ranked = rank(ok)
    for number, o in enumerate(ranked, 1):
        c = o.choice
        lines.append(f"| {number} | {c.b0} | {c.model} | {c.start} | {c.discretization} | "
                     f"{c.disturbance} | {_count(o, Finding.HOLDS)} | {_which(o)} | "
                     f"{o.cells_within_2x} | {o.rmse_within_2x} | {o.median_log_ratio:.2f} | "
                     f"{o.saturated} | "
                     + " | ".join(o.stability[law].cell() for law in LAWS) + " |")
    failed = [o for o in outcomes if o.results is None]
    if failed:
        lines += ["", f"{len(failed)} combinations diverged:", ""]
        lines += [f"- {o.choice.levels()}: {o.note}; stability: "
                  + ", ".join(f"{LAW_NAMES[law]} {o.stability[law].cell()}" for law in LAWS)
                  for o in failed]
    unanalysed = [o for o in outcomes if any(o.stability[law].stable is None for law in LAWS)]
    if unanalysed:
        notes = sorted({o.stability[law].note for o in unanalysed for law in LAWS
                        if o.stability[law].stable is None})
        lines += ["", f"{len(unanalysed)} combinations have no linearisation:", ""]
        lines += [f"- {note}" for note in notes]
    default = paper_match_choice()
    lines += [""] + _cells_table(ranked, default, tables)
    best_rmse = max(ok, key=lambda o: (o.rmse_within_2x, -o.median_log_ratio))
    default_rank = next((n for n, o in enumerate(ranked, 1) if o.choice == default), None)
    lines += ["## What the sweep shows", "",
              f"- The best-ranked combination reproduces {_count(ranked[0], Finding.HOLDS)} of "
              f"the {len(claims)} claims fully and {_count(ranked[0], Finding.ONE_READING)} on "
              f"one reading (claims {_which(ranked[0])}), and {ranked[0].cells_within_2x} of "
              f"{cells} printed cells within 2x. The most claims any combination reproduces "
              f"fully: {max(_count(o, Finding.HOLDS) for o in ok)}.",
              f"- The most printed RMSE cells matched within 2x by any combination: "
              f"{best_rmse.rmse_within_2x} of {rmse_cells} "
              f"({', '.join(best_rmse.choice.levels())}).",
              "- The printed tables are internally inconsistent (report.md), so no "
              "combination can match all of their cells.",
              (f"- The paper_match_* scenarios hold the combination ranked "
               f"{default_rank}: {', '.join(default.levels())}." if default_rank else
               "- The paper_match_* scenarios hold none of these combinations."),
              "- `exo stability` passes "
              + ", ".join(f"{LAW_NAMES[law]} in {_stable_share(outcomes, law)}"
                          for law in LAWS) + " of the "
              + (f"{len(outcomes) - len(unanalysed)} combinations with a linearisation "
                 f"({len(unanalysed)} have none, above)." if unanalysed
                 else f"{len(outcomes)} combinations."),
              ""]
    for i, claim in enumerate(claims):
        lines.append(f"- Claim {i + 1} ({claim}) holds in {_share(ok, i)} of the "
                     "combinations.")
    path.parent.mkdir(parents=True, exist_ok=True)
    lines += [""] + _paper_match_stability(path, outcomes, default, duration, params_files)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
