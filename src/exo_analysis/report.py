"""report.md of ``exo paper``: the tables, the claims' verdicts, the stability of each run,
the figures, written from the runs' summaries and series (:mod:`exo_analysis.paper` runs
and collects them; everything here is computed from the bags and their recorded
configuration)."""
from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path
from typing import Sequence

import numpy as np

from exo_common.stamps import JOINTS
from exo_trajectory.profiles import CgaPaper

from . import motion, plots, stability
from .paper import (
    LAW_NAMES,
    LAWS,
    NOMINAL_OF,
    PAPER,
    PAPER_MATCH,
    PAPER_RUN,
    PAPER_SCENARIOS,
    RANGE_SAMPLE_PERIOD,
    RESPONSE_WINDOW,
    RUN_SETS,
    STRIDE,
    TABLE_INDICES,
    ScenarioSet,
    compact,
    identity_deviation,
    printed_inconsistency,
    range_statement,
    verdicts,
)
from .series import STARTUP_WINDOW, describe_disturbance, peak_error


def describe_stability(report: stability.StabilityReport) -> str:
    """One line: the verdict, the largest |z| and every unstable interval."""
    radius, at, _ = report.largest
    line = f"{report.verdict()}, largest |z| {radius:.5f} at t = {at:.3f} s"
    if report.intervals:
        line += "; unstable " + "; ".join(i.describe() for i in report.intervals)
    return line


def _cell(text: str) -> str:
    """``text`` inside a markdown table cell (a bare | would split the cell)."""
    return text.replace("|", r"\|")


def _gain_pair(values) -> str:
    return "/".join(f"{v:g}" for v in values)


def describe_gains(gains) -> str:
    """The controller's tuning in words, [hip/knee] pairs."""
    b0 = ("b0_mode inertia (u = M_hat(q) v)" if gains.b0_mode == "inertia"
          else f"scalar b0 {_gain_pair(gains.b0)} rad/s² per N m")
    return (f"{b0}; ESO w0 {_gain_pair(gains.eso_bandwidth)} rad/s "
            f"({gains.eso_discretization}); PD-ADRC kp {_gain_pair(gains.kp)}, kd "
            f"{_gain_pair(gains.kd)}; SM-ADRC K {_gain_pair(gains.sm_K)}, c "
            f"{_gain_pair(gains.sm_c)}, {gains.sm_switching} switching, phi "
            f"{_gain_pair(gains.sm_boundary_layer)}; torque limit "
            f"{_gain_pair(gains.torque_limit)} N m")


def _paper_tables(scenarios: ScenarioSet, results, tables) -> list[str]:
    """Tables II-IV beside the paper's, for ``scenarios`` (the paper's three, in order)."""
    lines = []
    for scenario, key in zip(scenarios.scenarios, PAPER_SCENARIOS.values(), strict=True):
        printed = tables["tables"][key]
        lines += [f"### Table {key.split('_')[0]}: {printed['scenario']} (`{scenario}`)", "",
                  "| controller | joint | " + " | ".join(
                      f"{i.upper()} ours | paper | ratio" for i in TABLE_INDICES) + " |",
                  "|---|---|" + "---:|---:|---:|" * len(TABLE_INDICES)]
        for law in LAWS:
            for joint in JOINTS:
                ours = results[scenario][law].joints[joint]
                cells = []
                for index in TABLE_INDICES:
                    paper = printed[law][joint][index]
                    cells.append(f"{compact(ours[index])} | {compact(paper)} | "
                                 f"{compact(ours[index] / paper)}")
                lines.append(f"| {LAW_NAMES[law]} | {joint} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def _stability_table(scenarios, reports) -> list[str]:
    """Each run's exo stability verdict, and what was linearised."""
    lines = ["| scenario | controller | verdict | largest \\|z\\| | at t (s) | unstable "
             "intervals (from-to, largest \\|z\\| and when, the frequency of its mode) |",
             "|---|---|---|---:|---:|---|"]
    for scenario in scenarios:
        for law in LAWS:
            report = reports[(scenario, law)]
            radius, at, _ = report.largest
            intervals = "; ".join(i.describe() for i in report.intervals) or "none"
            lines.append(f"| {scenario} | {LAW_NAMES[law]} | **{report.verdict()}** | "
                         f"{radius:.5f} | {at:.3f} | {_cell(intervals)} |")
    first = reports[(scenarios[0], LAWS[0])]
    lines += ["", f"Analysed every {_spacing(first) * 1e3:g} ms along the reference at dt = "
              f"{first.dt:g} s: " + "; ".join(
                  f"{LAW_NAMES[law]}: {reports[(scenarios[0], law)].analysed}" for law in LAWS)
              + ".", ""]
    return lines


def _spacing(report: stability.StabilityReport) -> float:
    """s between the report's analysed times (each stands for the span up to the next)."""
    return report.times[1] - report.times[0] if len(report.times) > 1 else report.dt


def _when(t: float, report: stability.StabilityReport) -> tuple[str, stability.Interval | None]:
    """Where time ``t`` falls against the report's unstable intervals, in words, and the
    interval it is inside or last followed."""
    spacing = _spacing(report)
    for interval in report.intervals:
        if interval.start <= t < interval.end + spacing:
            return f"inside the unstable interval {interval.start:.3f}-{interval.end:.3f} s", \
                interval
    before = [i for i in report.intervals if i.end + spacing <= t]
    if not before:
        return "before any unstable interval", None
    last = before[-1]
    return (f"{(t - last.end) * 1e3:.0f} ms after the unstable interval "
            f"{last.start:.3f}-{last.end:.3f} s ends", last)


OSCILLATION_FLOOR = 10.0  # Hz: the reference's own content lies below; an instability's above


def oscillation_frequency(t: np.ndarray, signal: np.ndarray, start: float,
                          end: float) -> float | None:
    """Hz of the strongest spectral peak above OSCILLATION_FLOOR of ``signal`` over
    [start, end) (a straight line through it removed, Hann window); None if too short."""
    inside = (t >= start) & (t < end)
    if inside.sum() < 16:
        return None
    x, y = t[inside], signal[inside]
    y = (y - np.polyval(np.polyfit(x, y, 1), x)) * np.hanning(len(y))
    spectrum = np.abs(np.fft.rfft(y))
    frequencies = np.fft.rfftfreq(len(y), x[1] - x[0])
    above = frequencies >= OSCILLATION_FLOOR
    return float(frequencies[above][np.argmax(spectrum[above])])


def _instability_statement(reports, series, scenarios: ScenarioSet) -> list[str]:
    """How many runs of ``scenarios`` are unstable, and what the first unstable run of
    each law did in its run: its largest torques, and the frequency they oscillate at."""
    unstable = [(s, law) for s in scenarios.scenarios for law in LAWS
                if not reports[(s, law)].stable]
    if not unstable:
        return ["Every run of this configuration passes `exo stability`.", ""]
    total = len(scenarios.scenarios) * len(LAWS)
    parts = []
    for law in LAWS:
        flagged = [s for s, each in unstable if each == law]
        if not flagged:
            continue
        run, report = series[(flagged[0], law)], reports[(flagged[0], law)]
        torque = np.abs(run.torque)
        peaks = []
        for joint, name in enumerate(JOINTS):
            k = int(np.argmax(torque[:, joint]))
            where, interval = _when(run.t[k], report)
            peak = f"{name} {torque[k, joint]:.4g} N m at t = {run.t[k]:.3f} s, {where}"
            if interval is not None:
                hz = oscillation_frequency(run.t, run.torque[:, joint], interval.start,
                                           run.t[k] + run.dt)
                if hz is not None:
                    peak += (f" (from {interval.start:.3f} s to that peak the recorded "
                             f"{name} torque's strongest oscillation above "
                             f"{OSCILLATION_FLOOR:g} Hz is at {hz:.1f} Hz; the analysis: "
                             f"{interval.frequency_hz:.1f} Hz)")
            peaks.append(peak)
        parts.append(f"{LAW_NAMES[law]} is unstable on {', '.join(f'`{s}`' for s in flagged)}"
                     f". On `{flagged[0]}` (its torques figure below) its largest torques "
                     "are " + "; ".join(peaks))
    gains = series[unstable[0]].configuration().controller.gains
    why = (" docs/stability.md explains why scalar b0 does this: it leaves the hip-knee "
           "inertia coupling to the two observers." if gains.b0_mode == "scalar" else "")
    return [f"**Not a stable configuration.** `exo stability` flags {len(unstable)} of the "
            f"{total} runs. " + ". ".join(parts) + ". The paper says its oscillations are "
            "\"not due to unstable characteristics of controllers\"; for this configuration "
            "the linearisation says otherwise." + why, ""]


def _verdict_table(results, claims, scenarios: ScenarioSet) -> list[str]:
    lines = ["| claim | verdict | the numbers that decide it |", "|---|---|---|"]
    for verdict in verdicts(results, claims, scenarios):
        lines.append(f"| {verdict.claim} | **{verdict.finding.value}** | "
                     f"{_cell(verdict.evidence)} |")
    return lines + [""]


def _ours_table(scenarios, results) -> list[str]:
    columns = ("rmse", "iae", "ise", "iau", "max_abs_error", "tv_u", "tv_e")
    lines = ["| scenario | controller | joint | " + " | ".join(columns) + " |",
             "|---|---|---|" + "---:|" * len(columns)]
    for scenario in scenarios:
        for law in LAWS:
            for joint in JOINTS:
                values = results[scenario][law].joints[joint]
                lines.append(f"| {scenario} | {LAW_NAMES[law]} | {joint} | "
                             + " | ".join(compact(values[c]) for c in columns) + " |")
    return lines + [""]


def _largest_errors(series, results) -> list[str]:
    """The nominal runs' largest errors: in claim 4's window, before the disturbed runs'
    onset, and over the whole run, with when they occur."""
    rows, later = [], []
    for group in RUN_SETS:
        onset = min(series[(s, LAWS[0])].plant().disturbance.start_time
                    for s in group.disturbed)
        for law in LAWS:
            run = series[(group.nominal, law)]
            early = peak_error(run.t[run.t < onset], run.error[run.t < onset])
            whole = peak_error(run.t, run.error)
            startup = results[group.nominal][law].startup_peak
            for i, joint in enumerate(JOINTS):
                rows.append(f"| {group.nominal} | {LAW_NAMES[law]} | {joint} | "
                            f"{startup[i]:.4g} | {onset:g} | {early[i][1]:.4g} | "
                            f"{early[i][0]:.3f} | {whole[i][1]:.4g} | {whole[i][0]:.3f} |")
                if early[i][1] > startup[i]:
                    later.append(f"{LAW_NAMES[law]} {joint} on {group.nominal}, "
                                 f"{early[i][1]:.4g} rad at t = {early[i][0]:.3f} s "
                                 f"({startup[i]:.4g} rad within the window)")
    lines = ["## Start-up transient and the largest errors", "",
             f"Claim 4 is judged on the largest error of the first {STARTUP_WINDOW:g} s. The "
             "nominal runs' largest error over longer spans, and when it occurs: before the "
             "disturbed runs' onset, and over the whole run.", "",
             f"| scenario | controller | joint | max \\|e\\|, first {STARTUP_WINDOW:g} s (rad) "
             "| onset (s) | max \\|e\\| before it (rad) | at t (s) | max \\|e\\|, whole run "
             "(rad) | at t (s) |", "|---|---|---|---:|---:|---:|---:|---:|---:|", *rows, ""]
    if later:
        lines += [f"Larger than within the first {STARTUP_WINDOW:g} s, before the onset and "
                  "so outside the window claim 4 is judged on: " + "; ".join(later) + ".", ""]
    return lines


def _range_line(name, profile) -> str:
    samples = profile.sample_many(
        np.arange(int(round(PAPER_RUN / RANGE_SAMPLE_PERIOD))) * RANGE_SAMPLE_PERIOD)
    hip, knee = np.degrees(samples[:, 0]), np.degrees(samples[:, 3])
    return (f"| {name} | {hip.min():.1f} .. {hip.max():.1f} | {knee.min():.1f} .. "
            f"{knee.max():.1f} | {np.abs(samples[:, 1]).max():.2f} | "
            f"{np.abs(samples[:, 4]).max():.2f} |")


PAPER_FIGURES = (  # (number, joint, tracking or error, scenario) of the paper's Figs. 4-11
    (4, 0, "tracking", "paper_match_nominal"), (5, 1, "tracking", "paper_match_nominal"),
    (6, 0, "error", "paper_match_nominal"), (7, 1, "error", "paper_match_nominal"),
    (8, 0, "tracking", "paper_match_hip_disturbance"),
    (9, 0, "error", "paper_match_hip_disturbance"),
    (10, 1, "tracking", "paper_match_knee_disturbance"),
    (11, 1, "error", "paper_match_knee_disturbance"))


def figures(series, out: Path) -> dict[str, Path]:
    """The paper's Figs. 4-11 (the reproduction's runs), the disturbances' effect, torques,
    disturbance estimates, the stride and the leg's motion in the nominal runs."""
    fig_dir = out / "figures"
    scenarios = [s for group in RUN_SETS for s in group.scenarios]
    pair = {s: [series[(s, law)] for law in LAWS] for s in scenarios}
    described = {s: describe_disturbance(pair[s][0].plant().disturbance) for s in scenarios}
    made = {}
    for number, joint, kind, scenario in PAPER_FIGURES:
        name, draw = JOINTS[joint], (plots.tracking if kind == "tracking"
                                     else plots.tracking_error)
        what = "position" if kind == "tracking" else "tracking error"
        made[f"Fig. {number}: {name} {what}, {described[scenario]} (`{scenario}`)"] = draw(
            pair[scenario], joint, fig_dir / f"fig{number:02d}_{name}_{kind}_{scenario}.png",
            f"{name.capitalize()} {what}, {described[scenario]}, paper-matching "
            f"configuration (cf. paper Fig. {number})")
    for scenario in (s for group in RUN_SETS for s in group.disturbed):
        disturbance = pair[scenario][0].plant().disturbance
        made[f"disturbance effect, {scenario}"] = plots.disturbance_effect(
            [(series[(scenario, law)], series[(NOMINAL_OF[scenario], law)]) for law in LAWS],
            JOINTS.index(disturbance.joint), disturbance.start_time, RESPONSE_WINDOW,
            fig_dir / f"effect_{scenario}.png",
            f"Effect of the {described[scenario]} ({scenario})")
    estimated = (*PAPER_MATCH.scenarios, PAPER.nominal, STRIDE.nominal)
    for scenario in (*PAPER_MATCH.scenarios, *PAPER.scenarios, STRIDE.nominal):
        made[f"torques, {scenario}"] = plots.torques(
            pair[scenario], fig_dir / f"torques_{scenario}.png",
            f"Control torques, {scenario}: {described[scenario]}")
        if scenario not in estimated:
            continue
        for run in pair[scenario]:
            made[f"disturbance estimate, {scenario}, {LAW_NAMES[run.controller]}"] = \
                plots.disturbance_estimate(
                    run, fig_dir / f"disturbance_{scenario}_{run.controller}.png",
                    f"Lumped disturbance f and the ESO's estimate, {scenario}, "
                    f"{LAW_NAMES[run.controller]}")
    for joint, name in enumerate(JOINTS):
        made[f"stride, {name}"] = plots.tracking(
            pair[STRIDE.nominal], joint, fig_dir / f"stride_{name}_tracking.png",
            f"{name.capitalize()} position on the physiological stride ({STRIDE.nominal})")
        made[f"stride error, {name}"] = plots.tracking_error(
            pair[STRIDE.nominal], joint, fig_dir / f"stride_{name}_error.png",
            f"{name.capitalize()} tracking error on the physiological stride")
    for scenario in (group.nominal for group in RUN_SETS):
        for run in pair[scenario]:
            law = LAW_NAMES[run.controller]
            made[f"the leg's motion, {scenario}, {law}"] = motion.series_strip(
                run, fig_dir / f"motion_{scenario}_{run.controller}.png",
                f"The leg's motion, {scenario}, {law}")
    return made


def _stability_figures(reports, scenario: str, out: Path) -> list[str]:
    """The spectral-radius figure of both laws on ``scenario``, as report lines."""
    lines = []
    for law in LAWS:
        path = plots.spectral_radius(reports[(scenario, law)],
                                     out / "figures" / f"stability_{scenario}_{law}.png")
        title = f"exo stability, {scenario}, {LAW_NAMES[law]}"
        lines += [f"![{title}]({path.relative_to(out).as_posix()})", ""]
    return lines


CONFIGURATIONS = (  # (scenarios, section title, what they are)
    (PAPER_MATCH, "The reproduction: the paper-matching configuration",
     "the interpretation study's combination that best matches the printed tables "
     "(docs/reproduction.md), kept in the `paper_match_*` scenarios"),
    (PAPER, "The stable defaults",
     "`config/exo_defaults.yaml` on the `paper_*` scenarios, chosen so that `exo "
     "stability` passes every paper and stride scenario with both laws "
     "(docs/stability.md)"))


def write_report(out: Path, results, series, reports, tables, limits,
                 params_files: tuple[Path, ...] = (), sections: Sequence[str] = ()) -> Path:
    """report.md: for the paper-matching configuration and the stable defaults, tables,
    verdicts and ``reports`` (:func:`stability_reports`); then the largest errors, the
    inconsistency check, the stride, ``sections`` (markdown lines: the population's) and
    the figures. ``params_files``, the --params-file ones the runs had, are named."""
    made = figures(series, out)
    claims = tables["claims"]
    layered = "".join(f", then `{path}`" for path in params_files)
    lines = ["# Reproduction of the SM-ADRC exoskeleton paper", "",
             f"Generated by `exo paper` on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC. "
             "Every number below is computed from the bags in `bags/` (the code of "
             "`exo bag-metrics`); `runs/*/metrics.json` hold the live values of the same runs. "
             "Runs: lockstep through the ROS 2 graph, 1 kHz, `config/exo_defaults.yaml`, then "
             f"each scenario's file{layered}.",
             "", "The paper's three scenarios run with two controller configurations "
             "([hip/knee] pairs as the runs' bags recorded them):", ""]
    for scenarios, title, what in CONFIGURATIONS:
        gains = series[(scenarios.nominal, LAWS[0])].configuration().controller.gains
        lines.append(f"- **{title}**: {what}. {describe_gains(gains)}.")
    stride_gains = series[(STRIDE.nominal, LAWS[0])].configuration().controller.gains
    lines += [f"- The stride scenarios (`stride_*`): {describe_gains(stride_gains)}.", "",
              "The stability verdicts are those of `exo stability` (a frozen-time "
              "linearisation of the whole closed loop along the reference, "
              "docs/stability.md), computed from each run's configuration as its bag "
              "recorded it (the parameters in the bag's metadata), not from its signals.",
              "", "Units: RMSE in rad, IAE in rad s, ISE in rad² s, IAU in N m s (the paper "
              "prints rad and N m). Ratio = ours / paper. tv_u and tv_e: total variation per "
              "second of the torque (N m/s) and of the tracking error (rad/s).", ""]
    for scenarios, title, _ in CONFIGURATIONS:
        lines += [f"## {title}: Tables II-IV beside the paper's", ""]
        lines += _paper_tables(scenarios, results, tables)
        lines += [f"## {title}: the paper's claims", ""]
        lines += _verdict_table(results, claims, scenarios)
        lines += [f"## {title}: stability", ""]
        lines += _stability_table(scenarios.scenarios, reports)
        lines += _instability_statement(reports, series, scenarios)
        lines += _stability_figures(reports, scenarios.nominal, out)
    lines += _largest_errors(series, results)
    rows = printed_inconsistency(tables)
    off = sum(1 for row in rows if not 0.9 <= row[6] <= 1.1)
    lines += ["## The printed tables disagree with themselves", "",
              f"For a run of {PAPER_RUN:g} s, ISE = RMSE² · {PAPER_RUN:g} s. From the paper's "
              "own RMSE column:", "",
              f"| table | controller | joint | printed RMSE | printed ISE | RMSE² · "
              f"{PAPER_RUN:g} s | printed ISE / implied |", "|---|---|---|---:|---:|---:|---:|"]
    for table, law, joint, rmse, ise, implied, ratio in rows:
        lines.append(f"| {table.split('_')[0]} | {LAW_NAMES[law]} | {joint} | {rmse:.4g} | "
                     f"{ise:.4g} | {implied:.4g} | {ratio:.3g} |")
    runs = sum(len(by_law) for by_law in results.values())
    lines += ["", f"{off} of {len(rows)} printed rows are off by more than 10%"
              + (", so the printed RMSE and ISE columns cannot both be right. " if off
                 else ". ")
              + f"Ours: over our {runs} runs and both joints, RMSE² · T (T = N dt of the run) "
              f"differs from ISE by at most {identity_deviation(results):.1e} of ISE.", ""]
    stride = series[(STRIDE.nominal, LAWS[0])].configuration().trajectory.make_profile()
    lines += ["## A reference a human knee can follow", "",
              f"Both profiles over {PAPER_RUN:g} s (1 ms samples) against the limits the "
              f"checks use (hip {np.degrees(limits.position_min[0]):.0f} .. "
              f"{np.degrees(limits.position_max[0]):.0f} deg, knee "
              f"{np.degrees(limits.position_min[1]):.0f} .. "
              f"{np.degrees(limits.position_max[1]):.0f} deg, speeds up to "
              f"{limits.velocity_max[0]:g} / {limits.velocity_max[1]:g} rad/s):", "",
              "- " + range_statement("The literal fit `cga_paper`", CgaPaper(), limits),
              "- " + range_statement("The stride `cga_stride` (0-2 s repeated)", stride,
                                     limits), "",
              "| profile | hip range (deg) | knee range (deg) | max hip speed (rad/s) | "
              "max knee speed (rad/s) |", "|---|---|---|---:|---:|",
              _range_line("cga_paper (literal)", CgaPaper()),
              _range_line("cga_stride (0-2 s repeated)", stride), "",
              "Both controllers on the physiological stride (`stride_*` scenarios, the "
              "stable defaults):", ""]
    lines += _ours_table(STRIDE.scenarios, results)
    lines += ["## Our extension: the paper's claims checked on the stride", "",
              "Not the paper's claims as it made them: the paper ran only the literal fit. "
              "These are the same checks on the stride scenarios "
              f"({', '.join(f'`{s}`' for s in STRIDE.scenarios)}).", ""]
    lines += _verdict_table(results, claims, STRIDE)
    lines += ["## The stride: stability", ""]
    lines += _stability_table(STRIDE.scenarios, reports)
    lines += _instability_statement(reports, series, STRIDE)
    lines += ["## All indices of the paper scenarios, ours", ""]
    lines += _ours_table((*PAPER_MATCH.scenarios, *PAPER.scenarios), results)
    lines += list(sections)
    lines += ["## Figures", ""]
    for title, path in made.items():
        lines += [f"### {title}", "", f"![{title}]({path.relative_to(out).as_posix()})", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return report
