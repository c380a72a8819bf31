"""How exo reports an error: a usage error in one line with status 2, a run that failed in
one line with status 1, and anything else (a bug) with its traceback and status 1."""
import json
import signal
import subprocess
import sys
import textwrap

import pytest

from exo_analysis.bag import BagError, NotABag
from exo_analysis.paper import IncompleteBag
from exo_bench.pingpong import PingPongError
from exo_bringup.domain import DomainError, InvalidDomainId
from exo_bringup.orchestrator import GraphError, NoAnswer
from exo_cli import main as cli
from exo_cli import offline
from exo_common.errors import MissingDataFile, UsageError
from exo_controller.errors import DivergenceError
from exo_plant.simulator import StateDivergedError
from exo_sim.offline import ProfileRefused
from exo_sim.scenario import ScenarioError

OFFLINE = ["offline", "--scenario", "paper_nominal", "--duration", "0.5"]
RUN = ["run", "--scenario", "paper_nominal"]


@pytest.fixture(autouse=True)
def _sigterm_restored():
    """main() sets a SIGTERM handler for the process; give pytest its own back."""
    saved = signal.getsignal(signal.SIGTERM)
    yield
    signal.signal(signal.SIGTERM, saved)


def _raising(error):
    def raiser(*_args, **_kwargs):
        raise error
    return raiser


def _main(capsys, argv):
    """(exit status, stderr lines) of exo ``argv``, in this process."""
    status = cli.main(argv)
    return status, capsys.readouterr().err.strip().splitlines()


@pytest.mark.parametrize("error", [
    UsageError("--switch 9=sm_adrc: after the run's last sample"),
    ScenarioError("paper_nominal.yaml: exo_plant.dt: expected a number > 0"),
    InvalidDomainId("ROS_DOMAIN_ID='abc': expected an integer in 0..232"),
    NotABag("results/bag: not a rosbag2 bag (no metadata.yaml)"),
])
def test_a_usage_error_exits_2_in_one_line(capsys, monkeypatch, error):
    monkeypatch.setattr("exo_bringup.orchestrator.run_graph", _raising(error))
    assert _main(capsys, RUN) == (2, [f"exo: error: {error}"])


@pytest.mark.parametrize("error", [
    GraphError("exo_controller exited with status -9: ... (log: out/logs/exo_controller.log)"),
    NoAnswer("no answer from /exo_plant/start within 1 s"),
    DomainError("no free ROS domain in 101..232: 132 exo runs are running"),
    BagError("results/bag: cannot read the bag: File end magic is invalid."),
    IncompleteBag("paper_nominal_pd_adrc: the bag is missing messages"),
    PingPongError("the echo process never connected within 30 s"),
    ProfileRefused("profile 'cga_paper' leaves the enforced limits"),
    MissingDataFile("fastdds.xml: missing from the installed package exo_bringup"),
])
def test_a_run_that_failed_exits_1_in_one_line(capsys, monkeypatch, error):
    monkeypatch.setattr("exo_bringup.orchestrator.run_graph", _raising(error))
    assert _main(capsys, RUN) == (1, [f"exo: error: {error}"])


@pytest.mark.parametrize("error", [DivergenceError("observer state is not finite"),
                                   StateDivergedError("the plant's state became non-finite")])
def test_a_diverging_offline_run_exits_1_in_one_line_saying_so(capsys, monkeypatch, error):
    monkeypatch.setattr(offline, "run_offline", _raising(error))
    assert _main(capsys, OFFLINE) == (
        1, [f"exo: error: the closed loop diverged: {error}"])


def test_a_switch_after_the_run_is_a_usage_error(capsys):
    status, lines = _main(capsys, [*OFFLINE, "--switch", "0.7=sm_adrc"])
    assert status == 2 and len(lines) == 1
    assert lines[0].startswith("exo: error: --switch 0.7=sm_adrc: after the run's last sample")


def test_an_out_that_cannot_be_a_folder_is_a_usage_error_before_the_run(capsys, tmp_path,
                                                                        monkeypatch):
    monkeypatch.setattr(offline, "run_offline", lambda *a, **k: pytest.fail("the run started"))
    taken = tmp_path / "a_file"
    taken.write_text("")
    status, lines = _main(capsys, ["offline", "--scenario", "paper_nominal", "--out",
                                   str(taken / "out")])
    assert status == 2 and len(lines) == 1
    assert lines[0].startswith(f"exo: error: --out {taken / 'out'}: cannot be used as a folder")


def test_argparse_errors_exit_2():
    with pytest.raises(SystemExit) as stop:
        cli.main(["offline", "--scenario", "paper_nominal", "--duration", "soon"])
    assert stop.value.code == 2


@pytest.mark.parametrize("command, target, error", [
    ("offline", "exo_cli.offline.run_offline",
     "json.JSONDecodeError('Expecting value', 'not json', 0)"),
    ("offline", "exo_cli.offline.run_offline", "KeyError('hip')"),
    ("run", "exo_bringup.orchestrator.run_graph",
     "json.JSONDecodeError('Expecting value', 'not json', 0)"),
    ("run", "exo_bringup.orchestrator.run_graph", "ValueError('a bug')"),
])
@pytest.mark.e2e
def test_an_unexpected_error_keeps_its_traceback_and_exits_1(tmp_path, command, target,
                                                             error):
    """A bug (here raised where the run would be) is not a usage error, even when it is a
    ValueError: the traceback shows where it came from."""
    module, name = target.rsplit(".", 1)
    script = textwrap.dedent(f"""
        import importlib, json, sys
        def broken(*args, **kwargs):
            raise {error}
        setattr(importlib.import_module({module!r}), {name!r}, broken)
        from exo_cli.main import main
        sys.exit(main({[command, "--scenario", "paper_nominal", "--duration", "0.5"]!r}))
    """)
    path = tmp_path / "exo_with_a_bug.py"  # a file, so the traceback shows its lines
    path.write_text(script)
    result = subprocess.run([sys.executable, str(path)], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 1
    assert result.stderr.startswith("Traceback (most recent call last):")
    assert f"in broken\n    raise {error}" in result.stderr
    assert "exo: error" not in result.stderr


def test_an_unexpected_error_is_not_taken_for_a_failed_run(monkeypatch):
    monkeypatch.setattr(offline, "run_offline", _raising(json.JSONDecodeError("x", "doc", 0)))
    with pytest.raises(json.JSONDecodeError):
        cli.main(OFFLINE)
