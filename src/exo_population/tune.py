"""Tuning a law's gains across a population of legs (``exo tune``), with optuna.

A study searches one law's gains (exo_population.spaces: one SearchSpace per law) on one
scenario (``clinical_uncertain`` by default) for one population, sampled once from
``(size, seed)``: every trial runs the same patients through :func:`exo_sim.batch.run_batch`.
Each trial is scored (:func:`exo_population.evaluation.evaluate`) by two objectives, both
minimised:

- ``rmse_p95``: the 95th percentile over the patients of the worse joint's RMSE (rad);
- ``tv_u_p95``: the 95th percentile of the torque's total variation per second, both
  joints' summed (N m/s): what the two drives are asked to move;

and three constraints, each feasible at <= 0 (optuna's ``Trial.set_constraint``):

- ``torque``: the law keeps within the drives' limits: the 95th percentile over the
  patients of the time its command sat at the limit (clamped at the controller's
  ``torque_limit``, the worse joint), less :data:`CLAMP_TIME`, the observers' start-up
  allowance. A patient whose delivered torque reached the drive's limit (the smaller of
  the controller's and the plant's ``actuator.torque_limit`` where nonzero) counts as
  clamped throughout, as does one whose loop diverged. (The delivered peak alone would
  not do: the drive's limit acts before its torque lag, so behind a lag a clamped
  command never quite reaches it. And no clamping at all would not do: the observers
  start without the leg's weight, and the correction that follows sits at a 60 N m hip
  limit for some 20-100 ms for most patients above about 80 kg, however smooth the
  gains.)
- ``diverged``: no patient's loop, and not the scenario's own leg's, diverged or latched
  a safety fault (their number);
- ``stability``: ``exo stability`` passes on the scenario's own leg with the trial's gains
  (:func:`exo_analysis.stability.analyse`, every :data:`STABILITY_EVERY` s): the largest
  |z| less :data:`~exo_analysis.stability.UNSTABLE`.

A patient whose loop diverged counts as +inf in both objectives and in the ``torque``
constraint, larger than every finite value (its figures are NaN, which optuna refuses as
a value or a constraint): a percentile is +inf where it weighs such a patient. A patient
whose safety fault latched finished its run (at zero torque from the fault on): its
figures are finite and kept, and like a diverged one it fails the ``diverged`` constraint.

An infeasible trial keeps its reason (user attribute ``reason``). The scenario's own leg
(``nominal``) also runs with every trial (its indices are what ``exo offline`` prints for
the scenario with the trial's gains); it enters no objective, only the ``diverged``
constraint (a best.yaml whose own leg diverged or faulted would fail ``exo offline``).

Reproducible: a trial's parameters are a function of the seed, its place (its *slot*:
0, 1, ... in the order trials are run) and the trials of the batches before its own. Trials
run in batches of ``batch`` slots: batch b holds slots ``b * batch`` to
``(b + 1) * batch - 1``, and its parameters are sampled (:func:`batch_parameters`) by a
TPE sampler seeded from ``(seed, b)`` in an in-memory copy of the study that holds only the
finished trials of the batches before it; the real study takes them as enqueued trials.
So the same seed gives the same trials, whether a batch runs in this process or on a Dask
cluster, in one go or resumed from its storage at any slot: ``--trials 2`` then
``--trials 4`` gives the trials of ``--trials 4``. A trial whose process ended before it
was told (killed, interrupted; or enqueued and never asked) is marked failed when the
study is next opened, and its slot is run again: the finished trials are then the
uninterrupted run's, their trial numbers shifted past the failed ones.
"""
from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np

from exo_common.errors import ExoError, UsageError
from exo_sim.batch import Leg
from exo_sim.scenario import (
    ScenarioError,
    load_scenario,
    read_parameter_file,
    scenario_files,
)

from .evaluation import (
    CONSTRAINTS,
    STABILITY_EVERY,
    Population,
    TrialTask,
    constraints,
    evaluate,
    nominal_leg,
    reasons,
    refused,
)
from .spaces import CONTROLLERS, SPACES, SearchSpace
from .sweep import ScenarioRecipe, file_digest, parameters_digest

DEFAULT_SCENARIO = "clinical_uncertain"
PAPER_SCENARIO = "paper_match_nominal"  # its controller settings are "the paper's gains"
DEFAULT_BATCH = 4  # slots sampled together (and run in parallel on Dask)
STUDY_FILE = "study.db"
# of the study's identity (a user attribute); the spaces below are part of it. 2: a diverged
# patient's time at the limit is +inf (it was NaN), and PID's Tt follows its gains
FORMAT = 2
OBJECTIVES = ("rmse_p95", "tv_u_p95")
OBJECTIVE_LABELS = {"rmse_p95": "p95 worse-joint RMSE (rad)",
                    "tv_u_p95": "p95 TV(u), hip + knee (N m/s)"}
N_STARTUP_TRIALS = 10  # TPE's random trials before it models the history


class TuneError(ExoError, RuntimeError):
    """A study ran but cannot deliver what was asked (no feasible trial)."""




# -- the study's settings -------------------------------------------------------------
@dataclass(frozen=True)
class TuneSettings:
    """What ``exo tune`` was asked for (validated by :meth:`check`)."""

    controller: str
    population: Population
    trials: int
    out: Path
    scenario: str = DEFAULT_SCENARIO
    params_files: tuple[Path, ...] = ()
    storage: str | None = None  # an optuna RDB URL; None: sqlite at out/study.db
    batch: int = DEFAULT_BATCH
    every: float = STABILITY_EVERY

    def check(self) -> None:
        """Refuse a bad value with one line naming its option."""
        if self.controller not in SPACES:
            raise UsageError(f"--controller {self.controller!r}: expected one of "
                             + ", ".join(CONTROLLERS))
        for option, value in (("--trials", self.trials), ("--batch", self.batch)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise UsageError(f"{option}: expected an integer >= 1, got {value!r}")
        if self.storage is not None:
            storage_shown(self.storage)

    @property
    def study_name(self) -> str:
        return (f"{self.controller}__{self.scenario}__n{self.population.size}"
                f"__seed{self.population.seed}")

    @property
    def storage_url(self) -> str:
        return self.storage or f"sqlite:///{(self.out / STUDY_FILE).resolve()}"

    @cached_property
    def base_recipe(self) -> ScenarioRecipe:
        """The scenario with the ``--params-file`` layers, as a recipe (validated)."""
        return ScenarioRecipe.of(self.scenario, self.params_files)

    def recipe(self, gains: dict | None = None) -> ScenarioRecipe:
        """The scenario with the ``--params-file`` layers and then ``gains`` on top, as a
        recipe; a ScenarioError if it refuses the gains."""
        base = self.base_recipe
        overrides = {node: dict(params) for node, params in base.overrides.items()}
        overrides.setdefault("exo_controller", {}).update(gains or {})
        scenario = load_scenario(self.scenario, overrides)
        return ScenarioRecipe(self.scenario, overrides, parameters_digest(scenario))

    def identity(self) -> dict:
        """What the study records and a resumed run must match: everything its trials
        depend on (the engine is not: local and Dask give equal trials)."""
        space = SPACES[self.controller]
        document = {
            "format": FORMAT, "controller": self.controller, "scenario": self.scenario,
            "population": {"size": self.population.size, "seed": self.population.seed,
                           "legs": self.population.digest()},
            "params_files": [file_digest(path) for path in self.params_files],
            "parameters": self.recipe().digest, "batch": self.batch, "every": self.every,
            "space": space.describe(),
        }
        return json.loads(json.dumps(document))


# what a resumed run names when the stored identity differs, in this order
_COMPARED = (("--params-file", "params_files"), ("--batch", "batch"),
             ("the population's legs (another sampler)", "population"),
             ("the scenario's parameters (its files or the installation changed)",
              "parameters"),
             ("the search space (another exo-adrc)", "space"),
             ("the stability check's spacing", "every"), ("the study's format", "format"))


# -- the storage ----------------------------------------------------------------------
def storage_shown(url: str, option: str = "--storage") -> str:
    """``url`` as a message shows it (no password) if SQLAlchemy can parse it, else a
    UsageError naming ``option``."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        return make_url(url).render_as_string(hide_password=True)
    except (ArgumentError, ValueError, TypeError):
        raise UsageError(f"{option} {url!r}: not a database URL (expected e.g. "
                         "sqlite:///DIR/study.db or postgresql://USER@HOST/DB)") from None


def open_storage(url: str, option: str = "--storage"):
    """An optuna RDB storage at ``url``, or a UsageError in one line naming ``option``."""
    import optuna
    from sqlalchemy.exc import SQLAlchemyError

    shown = storage_shown(url, option)
    try:
        return optuna.storages.RDBStorage(url)
    except (SQLAlchemyError, ImportError, ValueError, OSError) as err:
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise UsageError(f"{option} {shown}: cannot open: {reason}") from None


def _quiet_optuna():
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)


def _tpe(seed: int):
    import optuna

    return optuna.samplers.TPESampler(seed=seed, multivariate=True,
                                      n_startup_trials=N_STARTUP_TRIALS)


def batch_seed(seed: int, batch: int) -> int:
    """The sampler's seed for batch ``batch`` of the study seeded ``seed``."""
    return int(np.random.SeedSequence([seed, batch]).generate_state(1)[0])


def batch_parameters(trials: Sequence, space: SearchSpace, seed: int, batch: int,
                     size: int) -> list[dict]:
    """The parameters of the ``size`` slots of batch ``batch``: sampled in an in-memory
    study holding ``trials`` (the finished trials of the batches before it) by a TPE
    sampler seeded from (``seed``, ``batch``), each slot asked after the one before (a
    running trial is a constant liar's)."""
    import optuna

    copy = optuna.create_study(directions=["minimize"] * len(OBJECTIVES),
                               sampler=_tpe(batch_seed(seed, batch)))
    copy.add_trials(trials)
    return [space.suggest(copy.ask()) for _ in range(size)]


# -- running a study ------------------------------------------------------------------
@dataclass
class Study:
    """An opened study: optuna's, the settings, and the two reference evaluations."""

    optuna_study: object
    settings: TuneSettings
    references: dict = field(default_factory=dict)  # "defaults", "paper" -> evaluation

    def slotted(self) -> list:
        """The finished trials, by slot."""
        import optuna

        done = [t for t in self.optuna_study.get_trials(deepcopy=False,
                                                        states=(optuna.trial.TrialState.COMPLETE,))]
        return sorted(done, key=lambda t: t.user_attrs["slot"])


def paper_gains() -> dict:
    """The paper-matching controller settings (:data:`PAPER_SCENARIO`'s exo_controller
    section) as parameters."""
    section = read_parameter_file(scenario_files(PAPER_SCENARIO)[1]).get("exo_controller", {})
    return {name: value for name, value in section.items() if name != "controller_type"}


def reference_tasks(settings: TuneSettings, legs: tuple[Leg, ...], ids: tuple[str, ...]
                    ) -> dict[str, TrialTask]:
    """The stable defaults (the scenario's own gains) and the paper's gains, as tasks.
    (For a law the paper has no gains for, the paper's settings are its observer and b0
    ones, with the law's default gains: tune_report.reference_name.)"""
    return {name: TrialTask(settings.controller, settings.recipe(gains), ids, legs,
                            settings.every)
            for name, gains in (("defaults", {}), ("paper", paper_gains()))}


def open_study(settings: TuneSettings, log: Callable[[str], None] = print) -> Study:
    """Create the study or open the stored one (its identity must be this one's), mark
    the trials a dead process left unfinished as failed, and evaluate the references if
    the study has not yet."""
    import optuna

    _quiet_optuna()
    settings.check()
    identity = settings.identity()  # validates the scenario and the parameter files
    storage = open_storage(settings.storage_url)
    where = "--storage" if settings.storage else f"--out {settings.out}"
    others = [name for name in optuna.study.get_all_study_names(storage)
              if name != settings.study_name]
    if settings.storage is None and others:
        raise UsageError(f"{where}: its {STUDY_FILE} holds another study ({others[0]}); "
                         "choose another --out")
    study = optuna.create_study(storage=storage, study_name=settings.study_name,
                                directions=["minimize"] * len(OBJECTIVES),
                                sampler=optuna.samplers.RandomSampler(settings.population.seed),
                                load_if_exists=True)
    stored = study.user_attrs.get("identity")
    if stored is None and study.get_trials(deepcopy=False):
        raise UsageError(f"{where}: holds a study named {settings.study_name} that exo tune "
                         "did not make; choose another")
    if stored is None:
        study.set_user_attr("identity", identity)
    elif stored != identity:
        option = next((option for option, key in _COMPARED
                       if stored.get(key) != identity[key]), "settings")
        raise UsageError(f"{where}: the stored study {settings.study_name} was run with "
                         f"other {option}; use the same, or another --out / --storage")
    states = optuna.trial.TrialState
    for trial in study.get_trials(deepcopy=False, states=(states.RUNNING,)):
        study.tell(trial.number, state=states.FAIL)  # its slot runs again
    # enqueued, never asked (the process ended between the two): optuna tells no WAITING
    # trial, and ask() takes the waiting ones first
    for _ in study.get_trials(deepcopy=False, states=(states.WAITING,)):
        study.tell(study.ask(), state=states.FAIL)
    opened = Study(study, settings, {name: study.user_attrs[f"reference.{name}"]
                                     for name in ("defaults", "paper")
                                     if f"reference.{name}" in study.user_attrs})
    if len(opened.references) < 2:
        log("evaluating the stable defaults and the paper's gains on the population")
        tasks = reference_tasks(settings, *_legs(settings))
        for name, task in tasks.items():
            opened.references[name] = evaluate(task)
            study.set_user_attr(f"reference.{name}", opened.references[name])
    return opened


def _legs(settings: TuneSettings) -> tuple[tuple[Leg, ...], tuple[str, ...]]:
    """The legs of every evaluation: the scenario's own, then the population's."""
    scenario = load_scenario(settings.scenario, params_files=settings.params_files)
    return ((nominal_leg(scenario), *settings.population.legs),
            ("nominal", *settings.population.ids))


class LocalTrials:
    """Evaluate a batch's trials one after the other in this process."""

    description = "local (this process)"

    def evaluate(self, tasks: Sequence[TrialTask]) -> Iterator[dict]:
        """The evaluations in the tasks' order, each as it is done."""
        return (evaluate(task) for task in tasks)


class DaskTrials:
    """Evaluate a batch's trials in parallel on a Dask cluster, one task per trial
    (the client of :class:`exo_population.engines.DaskEngine`)."""

    def __init__(self, engine):
        self.engine = engine
        self.description = engine.description

    def evaluate(self, tasks: Sequence[TrialTask]) -> Iterator[dict]:
        """Submit every task at once; the evaluations in the tasks' order."""
        from distributed import KilledWorker

        # pure=False: a key of its own, never shared with another client's task
        futures = self.engine.client.map(evaluate, list(tasks), pure=False)
        for future in futures:
            try:
                yield future.result()
            except KilledWorker as err:
                raise TuneError(f"a trial's worker died ({err}); the finished trials are "
                                "kept: run exo tune again to continue") from None


def run_study(study: Study, engine, log: Callable[[str], None] = print) -> int:
    """Run trials until the study holds ``settings.trials`` finished ones; how many ran."""
    import optuna

    settings, real = study.settings, study.optuna_study
    space = SPACES[settings.controller]
    legs, ids = _legs(settings)
    ran = 0
    while (slot := len(study.slotted())) < settings.trials:
        batch = slot // settings.batch
        first = batch * settings.batch
        earlier = [t for t in study.slotted() if t.user_attrs["slot"] < first]
        sampled = batch_parameters(earlier, space, settings.population.seed, batch,
                                   settings.batch)
        slots = range(slot, min(first + settings.batch, settings.trials))
        pending, tasks, evaluations = [], [], {}
        try:
            for number in slots:
                real.enqueue_trial(sampled[number - first])
                trial = real.ask()
                params = space.suggest(trial)
                trial.set_user_attr("slot", number)
                gains = space.gains(params)
                trial.set_user_attr("gains", gains)
                pending.append(trial)
                try:
                    tasks.append(TrialTask(settings.controller, settings.recipe(gains), ids,
                                           legs, settings.every))
                except ScenarioError as err:
                    evaluations[trial.number] = refused(str(err))
            results = iter(engine.evaluate(tasks))
            for done in slots:
                evaluation = evaluations.get(pending[0].number) or next(results)
                trial = pending.pop(0)  # told below, so never again in the cleanup
                try:
                    _tell(real, trial, evaluation)
                except BaseException:
                    real.tell(trial, state=optuna.trial.TrialState.FAIL,
                              skip_if_finished=True)
                    raise
                ran += 1
                log(_trial_line(trial.number, done + 1, settings.trials, evaluation))
        finally:
            for trial in pending:  # asked, not told: interrupted, or the evaluation failed
                real.tell(trial, state=optuna.trial.TrialState.FAIL,  # its slot runs again
                          skip_if_finished=True)
    return ran


def _tell(real, trial, evaluation: dict) -> None:
    """Record ``evaluation`` on ``trial``: its figures, constraints, reason and values."""
    values = constraints(evaluation)
    for name in CONSTRAINTS:
        trial.set_constraint(name, values[name])
    trial.set_user_attr("evaluation", evaluation)
    trial.set_user_attr("reason", "; ".join(reasons(evaluation)))
    real.tell(trial, [evaluation[name] for name in OBJECTIVES])


def feasible(evaluation: dict) -> bool:
    return all(value <= 0.0 for value in constraints(evaluation).values())


def _trial_line(number: int, done: int, total: int, evaluation: dict) -> str:
    verdict = "feasible" if feasible(evaluation) else \
        "infeasible: " + "; ".join(reasons(evaluation))
    seconds = evaluation.get("seconds", {})
    return (f"[{done:{len(str(total))}d}/{total}] trial {number}: p95 RMSE "
            f"{evaluation['rmse_p95']:.4g} rad, p95 TV(u) {evaluation['tv_u_p95']:.4g} N m/s, "
            f"{verdict} ({sum(seconds.values()):.2f} s)")
