"""``exo sweep``: a population of patients run with laws on scenarios (exo_population)."""
from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path

from exo_common.errors import UsageError
from exo_controller.adrc import CONTROLLER_TYPES
from exo_sim.scenario import list_scenarios

from .common import add_params_file, positive_count
from .engine_options import add_engine_options, chosen_engine

DEFAULT_SCENARIOS = ("clinical_uncertain",)


def register(commands) -> None:
    """Add ``exo sweep`` to the subcommands ``commands``."""
    sweep = commands.add_parser(
        "sweep", help="run a population of patients with laws on scenarios: runs.parquet, "
                      "summary.md, figures",
        description="Sample a population of patients (seeded), run every law on every "
                    "scenario for each of them with the batch engine, in chunks, on this "
                    "process or on Dask distributed, and write OUT/runs.parquet (one row "
                    "per run), OUT/summary.md, OUT/figures/ and OUT/patients/ID.yaml. An "
                    "interrupted sweep keeps its finished chunks; --resume continues it.")
    sweep.add_argument("--population", type=int, required=True, metavar="N",
                       help="number of patients")
    sweep.add_argument("--seed", type=int, required=True, metavar="S",
                       help="seed of the population sampler")
    sweep.add_argument("--controllers", metavar="A,B",
                       help="laws, comma-separated (default: all: "
                            + ",".join(CONTROLLER_TYPES) + ")")
    sweep.add_argument("--scenarios", metavar="S,T",
                       help="scenarios, comma-separated (default: "
                            + ",".join(DEFAULT_SCENARIOS) + ")")
    add_params_file(sweep)
    add_engine_options(sweep, "the chunks", "the CPUs this process may use")
    sweep.add_argument("--chunk-size", type=positive_count, metavar="LEGS",
                       help="the most patients per batch, the unit of work and of --resume: "
                            "the population is cut into equal slices no larger (default: "
                            "2500; the batch engine is fastest on thousands of legs at once, "
                            "docs/sweeps.md)")
    sweep.add_argument("--resume", action="store_true",
                       help="continue the interrupted sweep in OUT (its sweep.json must "
                            "match these arguments): run only the chunks it lacks")
    sweep.add_argument("--out", type=Path, required=True, metavar="DIR",
                       help="output directory")
    sweep.set_defaults(handler=run)


def _names(option: str, text: str | None, known, default) -> tuple[str, ...]:
    """The comma-separated names of ``option``, each known, none twice."""
    if text is None:
        return tuple(default)
    names = tuple(name.strip() for name in text.split(","))
    for name in names:
        if not name:
            raise UsageError(f"{option} {text!r}: an empty name; expected names separated "
                             "by commas")
        if name not in known:
            raise UsageError(f"{option}: unknown name {name!r}; known: {', '.join(known)}")
        if names.count(name) > 1:
            raise UsageError(f"{option}: {name!r} given twice")
    return names


def _count(number: int, noun: str) -> str:
    return f"{number} {noun}{'' if number == 1 else 's'}"


def _engine(args):
    """The engine the options ask for (not started)."""
    from exo_population.engines import DaskEngine, LocalEngine

    if chosen_engine(args) == "local":
        return LocalEngine
    if args.scheduler is not None:
        return lambda: DaskEngine.connect(args.scheduler)
    workers = args.workers or len(os.sched_getaffinity(0))
    return lambda: DaskEngine.local_cluster(workers)


def run(args) -> int:
    """``exo sweep``: plan, run (with a progress bar on a terminal), write the report."""
    from tqdm import tqdm

    from exo_population import report as sweep_report
    from exo_population import sweep as sweeps
    from exo_sim.patients import (
        PopulationRanges,
        sample_population,
        validate_population_size,
        validate_seed,
    )

    validate_population_size(args.population)
    validate_seed(args.seed)
    controllers = _names("--controllers", args.controllers, CONTROLLER_TYPES, CONTROLLER_TYPES)
    scenarios = _names("--scenarios", args.scenarios, list_scenarios(), DEFAULT_SCENARIOS)
    start_engine = _engine(args)
    ranges = PopulationRanges()
    sweep = sweeps.Sweep(
        tuple(sample_population(args.population, args.seed, ranges)),
        {"size": args.population, "seed": args.seed, "ranges": dataclasses.asdict(ranges)},
        controllers, scenarios, tuple(args.params_file),
        args.chunk_size or sweeps.DEFAULT_CHUNK_SIZE)
    # every mistake said before a cluster starts or anything is written
    sweeps.SweepFolder(args.out, sweep.population["size"]).check(sweep.identity(), args.resume)
    try:
        with start_engine() as engine:
            print(f"sweep: {_count(args.population, 'patient')} × "
                  f"{_count(len(controllers), 'law')} × {_count(len(scenarios), 'scenario')}"
                  f" = {_count(sweep.runs, 'run')} in {_count(len(sweep.chunks()), 'chunk')}, "
                  f"on {engine.description}", flush=True)
            with tqdm(total=sweep.runs, unit="run", file=sys.stderr, disable=None,
                      dynamic_ncols=True) as bar:
                outcome = sweeps.run_sweep(sweep, args.out, engine, args.resume, bar.update)
    except KeyboardInterrupt:
        chunks = Path(args.out) / sweeps.CHUNK_DIR
        if chunks.is_dir():
            print(f"exo sweep: the finished chunks are kept in {chunks}; the same command "
                  "with --resume runs the others", file=sys.stderr)
        raise
    rate = f", {outcome.ran / outcome.wall_time:.1f} runs/s" if outcome.ran else ""
    print(f"ran {outcome.ran} runs in {outcome.wall_time:.1f} s{rate}"
          + (f" ({outcome.resumed} done before)" if outcome.resumed else ""))
    print(f"wrote {outcome.runs_file}")
    written = sweep_report.write_report(args.out, sweep)
    print(f"wrote {written.summary}")
    for path in written.figures:
        print(f"wrote {path}")
    print(f"wrote {len(written.patient_files)} patient parameter files in "
          f"{Path(args.out) / 'patients'}")
    return 0
