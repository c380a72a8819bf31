"""exo sweep (exo_population): the runs it writes, resuming, Dask, the report, bad input.

Runs are shortened to SHORT s by a parameter file (exo_trajectory.duration), as a user
would shorten them."""
import importlib.metadata
import json
import math
import re
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest
from PIL import Image

from exo_cli import main as cli
from exo_common.errors import UsageError
from exo_population import report
from exo_population.engines import (
    SCHEDULER_TIMEOUT,
    DaskEngine,
    LocalEngine,
    parse_scheduler_address,
)
from exo_population.sweep import (
    COLUMNS,
    DEFAULT_CHUNK_SIZE,
    RUNS_FILE,
    ScenarioRecipe,
    Sweep,
    WorkerMismatch,
    run_sweep,
)
from exo_sim.batch import run_batch
from exo_sim.patients import PopulationRanges, sample_population
from exo_sim.scenario import load_scenario
from tests.cliutil import exo

SHORT = 0.3  # s per run
LAWS = ("pd_adrc", "sm_adrc")
SCENARIOS = ("clinical_uncertain", "paper_nominal")


@pytest.fixture(autouse=True)
def _sigterm_restored():
    """main() sets a SIGTERM handler for the process; give pytest its own back."""
    saved = signal.getsignal(signal.SIGTERM)
    yield
    signal.signal(signal.SIGTERM, saved)


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    path = tmp_path_factory.mktemp("params") / "short.yaml"
    path.write_text(f"exo_trajectory:\n  ros__parameters:\n    duration: {SHORT}\n")
    return path


def _sweep(short, size=6, seed=11, laws=LAWS, scenarios=SCENARIOS, chunk_size=4):
    """The Sweep that `exo sweep` makes of these arguments."""
    ranges = PopulationRanges()
    return Sweep(tuple(sample_population(size, seed, ranges)),
                 {"size": size, "seed": seed,
                  "ranges": json.loads(json.dumps(ranges.__dict__))},
                 tuple(laws), tuple(scenarios), (short,), chunk_size)


def _args(short, out, *extra, size=6, seed=11, chunk_size=4):
    """The arguments of `exo sweep` for _sweep(short, size, seed, chunk_size=chunk_size)."""
    return ["sweep", "--population", str(size), "--seed", str(seed), "--controllers",
            ",".join(LAWS), "--scenarios", ",".join(SCENARIOS), "--params-file", str(short),
            "--chunk-size", str(chunk_size), "--out", str(out), *extra]


@pytest.fixture(scope="module")
def swept(tmp_path_factory, short):
    """One `exo sweep` of 6 patients × 2 laws × 2 scenarios, chunks of 4 patients."""
    out = tmp_path_factory.mktemp("sweep") / "out"
    done = exo(*_args(short, out))
    assert done.returncode == 0, done.stderr
    return out, done


@pytest.mark.e2e
def test_runs_parquet_holds_the_batch_engines_runs_patient_by_patient(swept, short):
    out, done = swept
    table = pq.read_table(out / RUNS_FILE)
    patients = sample_population(6, 11)
    assert table.num_rows == 6 * len(LAWS) * len(SCENARIOS)
    row = 0
    for law in LAWS:  # plan order: law, scenario, patient
        for name in SCENARIOS:
            batch = run_batch(load_scenario(name, params_files=(short,)),
                              [p.leg for p in patients], law)
            part = table.slice(row, len(patients))
            assert part.column("controller").to_pylist() == [law] * len(patients)
            assert part.column("scenario").to_pylist() == [name] * len(patients)
            for patient, values in zip(patients, part.to_pylist(), strict=True):
                assert {k: values[k] for k in patient.row()} == patient.row()
                assert values["samples"] == batch.samples == round(SHORT / batch.dt)
                assert values["dt"] == batch.dt
            for column in COLUMNS:
                np.testing.assert_array_equal(part.column(column).to_numpy(),
                                              batch.columns[column], err_msg=column)
            row += len(patients)
    assert np.isfinite(table.column("hip_rmse").to_numpy()).all()
    assert "sweep: 6 patients × 2 laws × 2 scenarios = 24 runs in 8 chunks" in done.stdout


def test_each_finished_chunk_is_a_file_of_its_runs(swept):
    out, _ = swept
    names = sorted(p.name for p in (out / "chunks").iterdir())
    assert names == sorted(f"{law}__{name}__{span}.parquet" for law in LAWS
                           for name in SCENARIOS for span in ("0-2", "3-5"))
    chunk = pq.read_table(out / "chunks" / "sm_adrc__paper_nominal__3-5.parquet")
    runs = pq.read_table(out / RUNS_FILE)
    _assert_equal_tables(chunk, runs.slice(3 * 6 + 3, 3))


def _assert_equal_tables(a, b):
    """Equal column names and values, NaN equal to NaN (Table.equals counts NaN unequal)."""
    assert a.column_names == b.column_names and a.schema == b.schema
    for name in a.column_names:
        np.testing.assert_array_equal(a.column(name).to_numpy(zero_copy_only=False),
                                      b.column(name).to_numpy(zero_copy_only=False),
                                      err_msg=name)


def _median_cell(summary: str, heading: str, law: str, scenario: str) -> list[str]:
    section = summary.split(f"## {heading}\n", 1)[1].split("\n## ", 1)[0]
    for line in section.splitlines():
        if line.startswith(f"| {law} | {scenario} |"):
            return [cell.strip() for cell in line.strip("|").split("|")][2:]
    raise AssertionError(f"no row {law} {scenario} under {heading}")


def test_summary_md_and_the_figures_hold_the_runs_numbers(swept):
    out, done = swept
    runs = pq.read_table(out / RUNS_FILE).to_pydict()
    summary = (out / "summary.md").read_text()
    rows = [i for i, (law, name) in enumerate(zip(runs["controller"], runs["scenario"],
                                                  strict=True))
            if (law, name) == ("sm_adrc", "clinical_uncertain")]
    worst = np.maximum(np.take(runs["hip_rmse"], rows), np.take(runs["knee_rmse"], rows))
    median, p95, largest = _median_cell(summary, "Worst-joint RMSE (rad)", "sm_adrc",
                                        "clinical_uncertain")
    assert median == f"{np.median(worst):.4g}"
    assert p95 == f"{np.percentile(worst, 95, method='linear'):.4g}"
    assert largest == f"{worst.max():.4g}"
    knee_tv = np.take(runs["knee_tv_u"], rows)
    assert _median_cell(summary, "Knee TV(u) (N m/s)", "sm_adrc", "clinical_uncertain")[0] \
        == f"{np.median(knee_tv):.4g}"
    assert "| sm_adrc | clinical_uncertain | 6 | 0 | 0 |" in summary
    figures = sorted(p.name for p in (out / "figures").iterdir())
    assert figures == sorted([f"distributions__{name}.png" for name in SCENARIOS]
                             + [f"worst__{law}__{name}.png" for law in LAWS
                                for name in SCENARIOS])
    for name in figures:
        assert f"(figures/{name})" in summary
        with Image.open(out / "figures" / name) as image:
            assert image.format == "PNG" and image.width > 500
        assert f"wrote {out / 'figures' / name}" in done.stdout


def test_every_patient_of_a_small_population_has_its_parameter_file(swept, short):
    out, _ = swept
    patients = sample_population(6, 11)
    assert sorted(p.name for p in (out / "patients").iterdir()) == [
        f"{p.id}.yaml" for p in patients]
    patient = patients[4]
    scenario = load_scenario("paper_nominal", params_files=(out / "patients" /
                                                            f"{patient.id}.yaml",))
    assert scenario.parameters["exo_plant"]["model.m1"] == patient.leg.plant.m1
    assert scenario.parameters["exo_controller"]["nominal_model.I2"] == patient.leg.nominal.I2


@pytest.mark.e2e
def test_a_large_population_has_only_its_worst_patients_files(short, tmp_path, monkeypatch):
    # the rule with its thresholds made small: more patients than ALL_PATIENTS_UP_TO, so
    # only the WORST_PATIENTS worst get a file
    monkeypatch.setattr(report, "ALL_PATIENTS_UP_TO", 4)
    monkeypatch.setattr(report, "WORST_PATIENTS", 2)
    sweep = _sweep(short, laws=("sm_adrc",), scenarios=("clinical_uncertain",))
    run_sweep(sweep, tmp_path, LocalEngine())
    written = report.write_report(tmp_path, sweep)
    runs = pq.read_table(tmp_path / RUNS_FILE).to_pydict()
    worst = np.maximum(runs["hip_rmse"], runs["knee_rmse"])
    expected = [runs["id"][i] for i in np.argsort(-worst)[:2]]
    assert [p.stem for p in written.patient_files] == expected
    assert sorted(p.stem for p in (tmp_path / "patients").iterdir()) == sorted(expected)
    assert "## The 2 worst patients" in written.summary.read_text()


@pytest.mark.parametrize("size, chunk_size, sizes", [
    (10_000, DEFAULT_CHUNK_SIZE, [2500] * 4), (7, 2, [1, 2, 2, 2]), (6, 6, [6]),
    (5, 100, [5]), (3, 1, [1, 1, 1]),
])
def test_the_plan_cuts_the_population_into_near_equal_chunks(short, size, chunk_size, sizes):
    sweep = _sweep(short, size=size, chunk_size=chunk_size)
    chunks = sweep.chunks()
    assert [(c.law, c.scenario) for c in chunks] == [
        (law, name) for law in LAWS for name in SCENARIOS for _ in sizes]
    for first in range(0, len(chunks), len(sizes)):
        part = chunks[first:first + len(sizes)]
        assert [c.size for c in part] == sizes
        assert [c.first for c in part] == [0, *np.cumsum(sizes)[:-1]]
        assert part[-1].last == size - 1
    assert sweep.runs == sum(c.size for c in chunks)


class _Interrupt:
    """A progress callback that raises KeyboardInterrupt once ``after`` runs are done, as
    Ctrl-C would while the next run goes on."""

    def __init__(self, after: int):
        self.after, self.done = after, 0

    def __call__(self, runs: int) -> None:
        self.done += runs
        if self.done > self.after:
            raise KeyboardInterrupt


@pytest.mark.e2e
def test_a_resumed_sweep_equals_an_uninterrupted_one(short, tmp_path):
    sweep = _sweep(short, size=8, scenarios=("paper_nominal",), chunk_size=2)
    whole = run_sweep(sweep, tmp_path / "whole", LocalEngine())
    assert (whole.ran, whole.resumed) == (16, 0)

    out = tmp_path / "interrupted"
    with pytest.raises(KeyboardInterrupt):  # during the third chunk, after two were written
        run_sweep(sweep, out, LocalEngine(), progress=_Interrupt(after=4))
    kept = {p.name: p.stat().st_mtime_ns for p in (out / "chunks").iterdir()}
    assert sorted(kept) == ["pd_adrc__paper_nominal__0-1.parquet",
                            "pd_adrc__paper_nominal__2-3.parquet"]
    assert not (out / RUNS_FILE).exists()

    counted = _Interrupt(after=math.inf)
    resumed = run_sweep(sweep, out, LocalEngine(), resume=True, progress=counted)
    assert (resumed.ran, resumed.resumed, counted.done) == (12, 4, 16)
    assert {p.name: p.stat().st_mtime_ns for p in (out / "chunks").iterdir()
            if p.name in kept} == kept  # the finished chunks were not run again
    assert (out / RUNS_FILE).read_bytes() == (tmp_path / "whole" / RUNS_FILE).read_bytes()
    _assert_equal_tables(pq.read_table(out / RUNS_FILE),
                         pq.read_table(tmp_path / "whole" / RUNS_FILE))
    assert sorted(p.name for p in (out / "chunks").iterdir()) == sorted(
        p.name for p in (tmp_path / "whole" / "chunks").iterdir())  # no partial file left


@pytest.mark.e2e
def test_a_chunk_file_of_another_row_count_is_run_again(short, tmp_path):
    sweep = _sweep(short, size=8, scenarios=("paper_nominal",), chunk_size=2)
    whole = run_sweep(sweep, tmp_path / "whole", LocalEngine())
    out = tmp_path / "damaged"
    run_sweep(sweep, out, LocalEngine())
    short_chunk = out / "chunks" / "sm_adrc__paper_nominal__2-3.parquet"
    pq.write_table(pq.read_table(short_chunk).slice(0, 1), short_chunk)  # 1 row of 2
    not_parquet = out / "chunks" / "pd_adrc__paper_nominal__6-7.parquet"
    not_parquet.write_bytes(b"not a parquet file")
    resumed = run_sweep(sweep, out, LocalEngine(), resume=True)
    assert (resumed.ran, resumed.resumed) == (4, 12)
    assert pq.read_metadata(short_chunk).num_rows == 2
    assert (out / RUNS_FILE).read_bytes() == whole.runs_file.read_bytes()


def test_resume_refuses_another_population_of_the_same_size_seed_and_ranges(short,
                                                                             tmp_path):
    sweep = _sweep(short, size=3, laws=("pd_adrc",), scenarios=("paper_nominal",))
    run_sweep(sweep, tmp_path, LocalEngine())
    document = json.loads((tmp_path / "sweep.json").read_text())
    assert document["patients"] == sweep.patients_digest
    assert document["exo_adrc"] == importlib.metadata.version("exo-adrc")
    document["patients"] = "0" * 64  # as another sampler's patients would give
    document["exo_adrc"] = "0.0.1"
    (tmp_path / "sweep.json").write_text(json.dumps(document))
    with pytest.raises(UsageError) as refused:
        run_sweep(sweep, tmp_path, LocalEngine(), resume=True)
    assert str(refused.value) == (
        f"--resume: {tmp_path} holds another sweep: the population's patients (another "
        "sampler or tables) differ; exo-adrc version 0.0.1 there, "
        f"{importlib.metadata.version('exo-adrc')} here")


def test_an_out_that_is_a_file_is_refused_before_anything_starts(tmp_path, capsys):
    out = tmp_path / "a_file"
    out.write_text("mine\n")
    for extra in ([], ["--resume"], ["--engine", "dask"]):
        assert cli.main(["sweep", "--population", "2", "--seed", "1", *extra,
                         "--out", str(out)]) == 2
        assert capsys.readouterr().err.splitlines() == [
            f"exo: error: --out {out}: is a file, not a folder"]
    assert out.read_text() == "mine\n"


def _sigint_as_in_a_terminal():
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.slow
def test_a_sweep_stopped_by_a_signal_keeps_its_chunks_and_resumes(short, tmp_path):
    slow = tmp_path / "two_seconds.yaml"  # chunks long enough to signal between them
    slow.write_text("exo_trajectory:\n  ros__parameters:\n    duration: 2.0\n")
    args = ["sweep", "--population", "6", "--seed", "5", "--controllers", "pd_adrc",
            "--scenarios", "paper_nominal", "--params-file", str(slow), "--chunk-size", "1"]
    out = tmp_path / "stopped"
    sweep = subprocess.Popen([sys.executable, "-m", "exo_cli", *args, "--out", str(out)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             preexec_fn=_sigint_as_in_a_terminal)
    try:
        deadline = time.monotonic() + 120.0
        while not list((out / "chunks").glob("*.parquet")):
            assert sweep.poll() is None and time.monotonic() < deadline, sweep.stderr.read()
            time.sleep(0.02)
        sweep.send_signal(signal.SIGINT)
        _, stderr = sweep.communicate(timeout=120.0)
    finally:
        sweep.kill()
    assert sweep.returncode == 130, stderr
    assert [line for line in stderr.splitlines() if line][-2:] == [
        f"exo sweep: the finished chunks are kept in {out / 'chunks'}; the same command "
        "with --resume runs the others",
        "exo: interrupted (SIGINT); every process of the run was stopped"]
    kept = sorted(p.name for p in (out / "chunks").glob("*.parquet"))  # not a partial one
    assert 1 <= len(kept) < 6 and not (out / RUNS_FILE).exists()

    resumed = exo(*args, "--out", str(out), "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert f"({len(kept)} done before)" in resumed.stdout
    whole = exo(*args, "--out", str(tmp_path / "whole"))
    assert whole.returncode == 0, whole.stderr
    assert (out / RUNS_FILE).read_bytes() == (tmp_path / "whole" / RUNS_FILE).read_bytes()


def test_resume_refuses_another_sweep_naming_what_differs(swept, short, capsys):
    out, _ = swept
    before = (out / RUNS_FILE).read_bytes()
    assert cli.main(_args(short, out, "--resume", seed=12)) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"exo: error: --resume: {out} holds another sweep: --seed 11 there, 12 here"]
    assert cli.main(_args(short, out)) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"exo: error: --out {out}: holds a sweep already (sweep.json); use --resume to "
        "continue it or another --out"]
    other = short.with_name("other.yaml")
    other.write_text(short.read_text().replace(str(SHORT), "0.2"))
    assert cli.main([*_args(other, out), "--resume"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"exo: error: --resume: {out} holds another sweep: --params-file contents differ; "
        "the scenarios' resolved parameters differ"]
    assert (out / RUNS_FILE).read_bytes() == before


@pytest.mark.slow
def test_resuming_a_finished_sweep_runs_nothing_and_writes_the_same(swept, short, tmp_path):
    out, _ = swept
    before = (out / RUNS_FILE).read_bytes()
    done = exo(*_args(short, out), "--resume")
    assert done.returncode == 0, done.stderr
    assert "ran 0 runs" in done.stdout and "(24 done before)" in done.stdout
    assert (out / RUNS_FILE).read_bytes() == before


@pytest.mark.slow
def test_dask_with_two_workers_gives_the_local_runs(short, tmp_path):
    sweep = _sweep(short, chunk_size=2)  # 12 chunks for 2 workers
    local = run_sweep(sweep, tmp_path / "local", LocalEngine())
    # LocalCluster start-up on a loaded machine takes seconds: no time is asserted
    with DaskEngine.local_cluster(2) as engine:
        assert len(engine.client.scheduler_info()["workers"]) == 2
        remote = run_sweep(sweep, tmp_path / "dask", engine)
        # the same cluster as one the user already has: exo sweep --scheduler
        done = exo(*_args(short, tmp_path / "cli", "--scheduler",
                          engine.cluster.scheduler_address, chunk_size=2))
    assert remote.ran == local.ran == 24
    assert (tmp_path / "dask" / RUNS_FILE).read_bytes() == local.runs_file.read_bytes()
    assert done.returncode == 0, done.stderr
    assert f"on dask (scheduler {engine.cluster.scheduler_address}, 2 workers now)" \
        in done.stdout
    assert (tmp_path / "cli" / RUNS_FILE).read_bytes() == local.runs_file.read_bytes()


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.mark.slow
def test_an_unreachable_scheduler_is_one_line_within_the_timeout(tmp_path, capsys):
    address = f"tcp://127.0.0.1:{_free_port()}"
    start = time.monotonic()
    status = cli.main(["sweep", "--population", "2", "--seed", "1", "--scheduler", address,
                       "--out", str(tmp_path / "out")])
    elapsed = time.monotonic() - start
    err = capsys.readouterr().err.splitlines()
    assert status == 2
    assert len(err) == 1 and err[0].startswith(
        f"exo: error: --scheduler {address}: cannot connect within {SCHEDULER_TIMEOUT:g} s")
    assert elapsed < SCHEDULER_TIMEOUT + 15.0  # the timeout, not a hang
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_a_listener_that_never_answers_is_one_line_within_the_timeout():
    # accepts TCP connections (the kernel's backlog) but never speaks: Dask's handshake
    # alone would wait for ever
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        address = f"tcp://127.0.0.1:{silent.getsockname()[1]}"
        start = time.monotonic()
        with pytest.raises(UsageError) as refused:
            DaskEngine.connect(address, timeout=2.0)
        elapsed = time.monotonic() - start
    message = str(refused.value)
    assert "\n" not in message
    assert message.startswith(f"--scheduler {address}: cannot connect within 2 s ("), message
    assert elapsed < 2.0 + 5.0


@pytest.mark.parametrize("extra, message", [
    (["--population", "0"], "--population: expected an integer from 1 to"),
    (["--population", "many"], "argument --population: invalid int value"),
    (["--seed", "-1"], "--seed: expected an integer from 0 to"),
    (["--controllers", "pd_adrc,bang_bang"],
     "--controllers: unknown name 'bang_bang'; known: pd_adrc, sm_adrc, st_adrc"),
    (["--controllers", "pd_adrc,pd_adrc"], "--controllers: 'pd_adrc' given twice"),
    (["--controllers", "pd_adrc,"], "--controllers 'pd_adrc,': an empty name"),
    (["--scenarios", "moon_walk"], "--scenarios: unknown name 'moon_walk'; known: "
                                   "clinical_realistic, clinical_stride"),
    (["--engine", "dask", "--workers", "0"], "argument --workers: expected an integer >= 1"),
    (["--workers", "2"], "--workers: only with --engine dask"),
    (["--scheduler", "10.0.0.5:8786"], "argument --scheduler: expected tcp://HOST:PORT"),
    (["--scheduler", "tcp://10.0.0.5:99999"], "argument --scheduler: expected tcp://HOST:PORT"),
    (["--engine", "local", "--scheduler", "tcp://10.0.0.5:8786"],
     "--scheduler: only with --engine dask"),
    (["--scheduler", "tcp://10.0.0.5:8786", "--workers", "2"],
     "--workers: not with --scheduler"),
    (["--chunk-size", "0"], "argument --chunk-size: expected an integer >= 1"),
    (["--params-file", "/nonexistent/gains.yaml"], "/nonexistent/gains.yaml: cannot read"),
])
def test_bad_options_are_refused_in_one_line(extra, message, tmp_path, capsys):
    argv = ["sweep", "--population", "3", "--seed", "1", "--out", str(tmp_path / "out")]
    for option, value in zip(extra[::2], extra[1::2], strict=True):
        if option in argv:
            argv[argv.index(option) + 1] = value
        else:
            argv += [option, value]
    try:
        status = cli.main(argv)
    except SystemExit as stop:  # argparse's way out
        status = stop.code
    err = capsys.readouterr().err.splitlines()
    assert status == 2
    assert len(err) == 1 and err[0].startswith("exo: error: ") and message in err[0], err
    assert not (tmp_path / "out").exists()


def test_resume_needs_a_sweep_to_resume(tmp_path, capsys):
    assert cli.main(["sweep", "--population", "3", "--seed", "1", "--resume",
                     "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"exo: error: --resume: {tmp_path} holds no sweep to resume (no sweep.json)"]


@pytest.mark.parametrize("address", ["tcp://10.0.0.5:8786", "tcp://scheduler.local:8786",
                                     "tcp://[::1]:8786", "tcp://node-7:1"])
def test_a_scheduler_address_is_tcp_host_port(address):
    assert parse_scheduler_address(address) == address


@pytest.mark.parametrize("address", ["10.0.0.5:8786", "tcp://10.0.0.5", "tcp://:8786",
                                     "tcp://10.0.0.5:0", "tls://10.0.0.5:8786",
                                     "tcp://10.0.0.5:8786/x"])
def test_a_malformed_scheduler_address_is_refused(address):
    with pytest.raises(ValueError, match=re.escape(f"--scheduler {address!r}: expected")):
        parse_scheduler_address(address)


def test_a_recipe_loads_the_scenario_its_parameter_files_give(short):
    recipe = ScenarioRecipe.of("clinical_uncertain", (short,))
    assert recipe.overrides == {"exo_trajectory": {"duration": SHORT}}
    assert recipe.load().parameters == load_scenario(
        "clinical_uncertain", params_files=(short,)).parameters


def test_a_worker_resolving_other_parameters_refuses_the_chunk(short):
    recipe = ScenarioRecipe.of("paper_nominal", (short,))
    other = ScenarioRecipe(recipe.name, {"exo_trajectory": {"duration": 0.2}}, recipe.digest)
    with pytest.raises(WorkerMismatch, match="install the same exo-adrc"):
        other.load()
