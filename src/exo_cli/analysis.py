"""``exo bag-metrics``, ``exo paper``, ``exo stability``, ``exo compare`` and ``exo plot``:
the indices, figures and reports of recorded bags, the paper's study, the frozen-time
stability and the laws side by side (exo_analysis, exo_population.comparison)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from exo_common.errors import UsageError
from exo_controller.adrc import CONTROLLER_TYPES
from exo_sim.results import metrics_table, write_metrics_json
from exo_sim.scenario import load_scenario

from .common import PARAMS_FILE_HELP, RUN_FAILED, add_params_file, output_folder, print_progress


def register(commands) -> None:
    """Add ``exo bag-metrics``, ``exo paper``, ``exo stability``, ``exo compare`` and
    ``exo plot`` to the subcommands ``commands``."""
    bag = commands.add_parser(
        "bag-metrics", help="recompute the indices from a recorded bag alone",
        description="Read /joint_states and /exo/reference from a bag recorded by "
                    "exo run --bag and print the indices (and, with --out, write metrics.json).")
    bag.add_argument("bag", type=Path, metavar="BAG", help="bag directory")
    bag.add_argument("--out", type=Path, metavar="DIR", help="write DIR/metrics.json")
    bag.set_defaults(handler=_bag_metrics)

    paper = commands.add_parser(
        "paper", help="the paper's study through the graph: report.md, figures, bags",
        description="Run the paper scenarios with the paper-matching configuration "
                    "(paper_match_*) and with the stable defaults (paper_*), and the stride "
                    "scenarios, with both laws through the graph (lockstep, recorded), then "
                    "write report.md with Tables II-IV beside the paper's, the claims' "
                    "verdicts, each run's exo stability verdict and the figures, all from "
                    "the bags (the stability from the configuration each bag recorded).")
    paper.add_argument("--out", type=Path, metavar="DIR",
                       help="output directory (default: results/paper; with --study, "
                            "where reproduction.md is written)")
    paper.add_argument("--duration", type=float, metavar="T",
                       help="seconds per run (default: the scenarios', 8 s); not with "
                            "--from-bags")
    add_params_file(paper, PARAMS_FILE_HELP + ", on every run of the study; not with "
                    "--from-bags, and with --study only with --out")
    paper.add_argument("--population", type=int, default=None, metavar="N",
                       help="patients of the report's population section (every law on "
                            "clinical_uncertain with the paper's gains, the stable defaults "
                            "and the tuned gains; default: exo_population.comparison."
                            "POPULATION, 200); 0 leaves the section out")
    paper.add_argument("--from-bags", action="store_true",
                       help="do not run: regenerate report.md and the figures from OUT/bags")
    paper.add_argument("--study", action="store_true",
                       help="instead, run the interpretation study with the offline engine "
                            "and write OUT/reproduction.md, or without --out the project's "
                            "docs/reproduction.md (only at the scenarios' duration: a "
                            "shorter study needs --out)")
    paper.set_defaults(handler=_paper)

    stability = commands.add_parser(
        "stability", help="frozen-time linear stability of a scenario's closed loop",
        description="Linearise the whole closed loop (plant, both discrete ESOs, the law's "
                    "linear part, the b0 conversion) about the scenario's reference at its dt, "
                    "every --every s; print every interval where the spectral radius exceeds "
                    "1 and its mode's frequency; write OUT/stability.json and "
                    "OUT/stability.png. Exit status 1 when any interval is unstable.")
    stability.add_argument("--scenario", required=True, help="scenario name (exo scenarios)")
    stability.add_argument("--controller", choices=CONTROLLER_TYPES,
                           help="control law (default: the scenario's)")
    stability.add_argument("--every", type=float, metavar="S",
                           help="seconds between analysed times (default: "
                                "exo_analysis.stability.DEFAULT_EVERY, 0.005)")
    add_params_file(stability)
    stability.add_argument("--out", type=Path, metavar="DIR",
                           help="output directory (default: "
                                "results/stability/SCENARIO_CONTROLLER)")
    stability.set_defaults(handler=_stability)

    compare = commands.add_parser(
        "compare", help="every law offline on the paper's nominal run and the clinical "
                        "scenarios, side by side",
        description="Run every law (controller_type) offline on paper_nominal, "
                    "clinical_stride, clinical_realistic and clinical_uncertain; write "
                    "OUT/compare.md, OUT/compare.json and one torque figure per scenario, "
                    "each run beside its exo stability verdict.")
    add_params_file(compare, PARAMS_FILE_HELP + ", on every run")
    compare.add_argument("--out", type=Path, metavar="DIR",
                         help="output directory (default: results/compare)")
    compare.set_defaults(handler=_compare)

    plot = commands.add_parser("plot", help="draw the figures of a recorded bag",
                               description="Tracking, error, torque and (when recorded) "
                                           "disturbance-estimate figures of one bag, a "
                                           "stick-figure strip of the leg (a pose every "
                                           "0.25 s, the reference ghosted) and an "
                                           "animated GIF of the run.")
    plot.add_argument("bag", type=Path, metavar="BAG", help="bag directory")
    plot.add_argument("--out", type=Path, metavar="DIR",
                      help="output directory (default: BAG_figures beside the bag, so the "
                           "bags of one folder keep their figures apart)")
    plot.set_defaults(handler=_plot)


def _bag_metrics(args) -> int:
    from exo_analysis.bag import bag_metrics

    summary = bag_metrics(args.bag)
    print(f"{args.bag}: {summary['samples']} samples, dt {summary['dt']:g} s"
          + (f", {summary['lost_samples']} lost" if summary["lost_samples"] else ""))
    print(metrics_table(summary["joints"]))
    if args.out:
        print(f"wrote {write_metrics_json(args.out, dict(summary, bag=str(args.bag)))}")
    return 0


def _paper(args) -> int:
    from exo_analysis import paper
    from exo_analysis import report as report_md

    if args.population not in (None, 0):  # refused before the graph runs, not after
        from exo_sim.patients import validate_population_size

        validate_population_size(args.population)
    if args.from_bags and args.study:
        raise UsageError("--from-bags: not with --study (the study runs the offline engine, "
                         "it reads no bags)")
    if args.from_bags and args.duration is not None:
        raise UsageError("--from-bags: not with --duration (the bags' runs fix the duration)")
    params_files = tuple(args.params_file)
    if args.from_bags and params_files:
        raise UsageError("--from-bags: not with --params-file (the bags' runs fix the "
                         "parameters)")
    if args.duration is not None:
        load_scenario("paper_nominal", {"exo_trajectory": {"duration": args.duration}},
                      params_files=params_files)
        onset = paper.latest_disturbance_start(params_files)
        shortest = onset + paper.RESPONSE_WINDOW
        if args.duration < shortest:
            raise UsageError(f"--duration: expected at least {shortest:g} s (the disturbances "
                             f"act from {onset:g} s and their effect is measured over "
                             f"{paper.RESPONSE_WINDOW:g} s), got {args.duration:g}")
    if args.study:
        from exo_analysis import study

        full = load_scenario("paper_nominal", params_files=params_files).trajectory.duration
        if args.out is None and args.duration not in (None, full):
            raise UsageError(f"--duration {args.duration:g} with --study: the project's "
                             f"{study.DOCUMENT.name} is the {full:g} s study; give --out DIR")
        if args.out is None and params_files:
            raise UsageError("--params-file with --study: the project's "
                             f"{study.DOCUMENT.name} is the study of the shipped parameters; "
                             "give --out DIR")
        path = study.DOCUMENT if args.out is None else args.out / study.DOCUMENT.name
        outcomes = study.sweep(study.all_choices(), args.duration,
                               progress=lambda line: print(line, flush=True),
                               params_files=params_files)
        print(f"wrote {study.write_study(path, outcomes, args.duration, params_files)}")
        return 0

    def progress(number, total, name, document):
        t = document["timing"]
        print(f"[{number:2d}/{total}] {name}: {document['samples']} samples, "
              f"{t['real_time_factor']:.2f}x real time, RMSE hip "
              f"{document['joints']['hip']['rmse']:.4g} knee "
              f"{document['joints']['knee']['rmse']:.4g} rad", flush=True)

    out = args.out or Path("results") / "paper"
    bags = (paper.recorded_bags(out) if args.from_bags
            else paper.run_all(out, args.duration, progress, params_files))
    results, series = paper.summarise(bags)
    reports = paper.stability_reports(series)
    limits = load_scenario("paper_nominal", params_files=params_files).trajectory.limits
    tables = paper.load_paper_tables()
    # the population's runs as long as the graph's (so --from-bags gives the same report)
    duration = next(iter(series.values())).parameters["exo_trajectory"]["duration"]
    sections = _population_section(args, out, duration)
    report = report_md.write_report(out, results, series, reports, tables, limits,
                                    params_files, sections)
    for label, scenarios in (("paper-matching (the reproduction)", paper.PAPER_MATCH),
                             ("stable defaults", paper.PAPER),
                             ("stride (our extension)", paper.STRIDE)):
        for verdict in paper.verdicts(results, tables["claims"], scenarios):
            print(f"{label}: claim: {verdict.claim}: {verdict.finding.value}")
        for scenario in scenarios.scenarios:
            for law in paper.LAWS:
                print(f"{label}: stability: {scenario} {paper.LAW_NAMES[law]}: "
                      f"{report_md.describe_stability(reports[(scenario, law)])}")
    print(f"report: {report}")
    return 0


def _population_section(args, out: Path, duration: float) -> list[str]:
    """exo paper's population section, runs of ``duration`` s (markdown lines; none with
    --population 0)."""
    from exo_population import comparison

    size = comparison.POPULATION if args.population is None else args.population
    if size == 0:
        return []
    found = comparison.compare(size=size, duration=duration,
                               progress=lambda line: print(line, flush=True))
    figure = comparison.figure(found, out / "figures" / "population.png")
    return comparison.markdown(found, figure.relative_to(out).as_posix())


def _stability(args) -> int:
    from exo_analysis import plots, stability

    scenario = load_scenario(args.scenario, params_files=tuple(args.params_file))
    law = args.controller or scenario.controller.controller_type
    out = output_folder(args.out or Path("results") / "stability" / f"{scenario.name}_{law}")
    every = stability.DEFAULT_EVERY if args.every is None else args.every
    report = stability.analyse(scenario, law, every,
                               progress=print_progress if sys.stderr.isatty() else None)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    radius, at, _ = report.largest
    print(f"{scenario.name}  {law}  dt {report.dt:g} s: {report.verdict()}; largest |z| "
          f"{radius:.5f} at t = {at:.3f} s ({len(report.times)} times analysed)")
    print(f"analysed: {report.analysed}")
    for interval in report.intervals:
        print(f"unstable {interval.describe()}")
    path = out / "stability.json"
    path.write_text(json.dumps(report.as_json(), indent=1) + "\n", encoding="utf-8")
    print(f"wrote {path}")
    print(f"wrote {plots.spectral_radius(report, out / 'stability.png')}")
    return 0 if report.stable else RUN_FAILED


def _compare(args) -> int:
    import time

    from exo_analysis import compare

    out = output_folder(args.out or Path("results") / "compare")
    start = time.perf_counter()
    rows = compare.compare(params_files=tuple(args.params_file),
                           progress=lambda line: print(line, flush=True))
    seconds = time.perf_counter() - start
    print("\n".join(compare.table(rows)))
    for path in compare.write(out, rows, seconds):
        print(f"wrote {path}")
    return 0


def _plot(args) -> int:
    from exo_analysis import motion, plots
    from exo_analysis.series import read_series

    series = read_series(args.bag)
    bag = args.bag.resolve()
    out = args.out or bag.parent / f"{bag.name}_figures"
    for path in (*plots.run_figures(series, out), *motion.run_pictures(series, out)):
        print(f"wrote {path}")
    return 0

