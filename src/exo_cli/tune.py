"""``exo tune``: a law's gains tuned across a population of patients with optuna
(exo_population.tune; docs/tuning.md)."""
from __future__ import annotations

from pathlib import Path

from exo_controller.adrc import CONTROLLER_TYPES

from .common import add_params_file, output_folder, positive_count
from .engine_options import add_engine_options, chosen_engine


def register(commands) -> None:
    """Add ``exo tune`` to the subcommands ``commands``. (exo_population.tune is imported
    only to run: it loads scipy and optuna, which no other command needs.)"""
    tune = commands.add_parser(
        "tune", help="tune a law's gains across a population of patients (optuna): the "
                     "Pareto front of RMSE against TV(u), best.yaml",
        description="Sample a population of patients once (seeded) and run a "
                    "multi-objective optuna study of the law's gains on it: minimise the "
                    "population's 95th-percentile RMSE (worse joint) and 95th-percentile "
                    "TV(u), subject to the drives' torque limits, no diverged patient and "
                    "exo stability passing on the scenario's own leg. Writes "
                    "OUT/trials.csv, OUT/pareto.csv, OUT/pareto.md, OUT/pareto.png and "
                    "OUT/best.yaml (a parameter file for --params-file). Reproducible from "
                    "--seed; running again with the same OUT (or --storage) continues the "
                    "study to --trials in all.")
    tune.add_argument("--controller", required=True, choices=CONTROLLER_TYPES,
                      help="the law whose gains are tuned")
    tune.add_argument("--population", type=int, required=True, metavar="N",
                      help="number of patients")
    tune.add_argument("--seed", type=int, required=True, metavar="S",
                      help="seed of the population sampler and of the study's sampler")
    tune.add_argument("--trials", type=positive_count, required=True, metavar="T",
                      help="finished trials the study holds at the end (in all, counting "
                           "those of earlier runs)")
    tune.add_argument("--scenario", help="the scenario the trials run (default: "
                      "exo_population.tune.DEFAULT_SCENARIO, clinical_uncertain)")
    add_params_file(tune)
    tune.add_argument("--storage", metavar="URL",
                      help="an optuna RDB storage URL, e.g. postgresql://USER@HOST/DB "
                           "(default: sqlite at OUT/study.db)")
    tune.add_argument("--batch", type=positive_count, metavar="B",
                      help="trials sampled together, run in parallel on Dask; part of the "
                           "study's settings (default: exo_population.tune.DEFAULT_BATCH, "
                           "4)")
    add_engine_options(tune, "a batch's trials", "the batch")
    tune.add_argument("--out", type=Path, required=True, metavar="DIR",
                      help="output directory (and the study's sqlite storage)")
    tune.set_defaults(handler=run)


def _engine(args, batch: int):
    """A context manager giving the trials' engine the options ask for (not started); a
    LocalCluster has a worker per trial of a ``batch`` unless --workers says."""
    from contextlib import contextmanager, nullcontext

    from exo_population.engines import DaskEngine
    from exo_population.tune import DaskTrials, LocalTrials

    if chosen_engine(args) == "local":
        return lambda: nullcontext(LocalTrials())

    @contextmanager
    def on_dask():
        with (DaskEngine.connect(args.scheduler) if args.scheduler else
              DaskEngine.local_cluster(args.workers or batch)) as engine:
            yield DaskTrials(engine)

    return on_dask


def run(args) -> int:
    """``exo tune``: open (or resume) the study, run its trials, write and summarise."""
    from exo_population import tune, tune_report
    from exo_sim.patients import validate_population_size, validate_seed

    validate_population_size(args.population)
    validate_seed(args.seed)
    batch = args.batch or tune.DEFAULT_BATCH
    start_engine = _engine(args, batch)
    settings = tune.TuneSettings(
        args.controller, tune.Population.sample(args.population, args.seed), args.trials,
        args.out, args.scenario or tune.DEFAULT_SCENARIO, tuple(args.params_file),
        args.storage, batch)
    settings.check()
    settings.identity()  # the scenario and the parameter files, before OUT is made
    output_folder(args.out)
    with start_engine() as engine:  # first: an unreachable scheduler fails before work
        study = tune.open_study(settings, log=lambda line: print(line, flush=True))
        print(f"tune: {settings.controller} on {settings.scenario}, "
              f"{settings.population.size} patients, {len(study.slotted())} of "
              f"{settings.trials} trials done, on {engine.description}", flush=True)
        ran = tune.run_study(study, engine, log=lambda line: print(line, flush=True))
    outputs = tune_report.write_outputs(study)
    for line in tune_report.summary(study, outputs, ran):
        print(line)
    for path in outputs.paths:
        print(f"wrote {path}")
    if outputs.chosen is None:
        raise tune.TuneError(f"no feasible trial among {len(study.slotted())}: the reasons "
                             f"are in {settings.out / tune_report.TRIALS_FILE}")
    return 0
