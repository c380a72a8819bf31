"""run_node through real processes: whatever ends a node, its safe_stop runs first with the
reason, and a failed callback ends the process with that callback's error."""
import os
import signal
import subprocess
import sys

import pytest

from exo_bringup.domain import lease_domain
from exo_bringup.environment import ros_environment
from exo_common.ros import PARENT_PID_ENV

pytestmark = pytest.mark.ros


@pytest.fixture
def node_env():
    lease = lease_domain({})
    yield dict(os.environ, **ros_environment(lease.domain_id))
    lease.release()


def _start(mode, env, serving=False):
    process = subprocess.Popen([sys.executable, "-m", "tests.exo_common.stopping_node", mode],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=env)
    if serving:  # until it serves its hot path
        assert process.stdout.readline().strip() == "ticking", process.communicate()
    return process


def test_a_failing_hot_path_callback_ends_the_node_with_its_error_after_the_safe_stop(
        node_env):
    process = _start("raise", node_env)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 1
    assert stdout.splitlines()[-1] == "safe_stop: RuntimeError: tick 3 failed"
    assert "Traceback" in stderr  # a bug: its traceback, then the one-line reason
    assert stderr.strip().splitlines()[-1] == \
        "error: stopping_node: RuntimeError: tick 3 failed"


def test_stop_node_ends_the_node_with_its_code_after_the_safe_stop(node_env):
    process = _start("stop_node", node_env)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 3
    assert stdout.splitlines()[-1] == "safe_stop: tick 3 ends it"
    assert stderr.strip().splitlines()[-1] == "error: stopping_node: tick 3 ends it"
    assert "Traceback" not in stderr


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_ends_the_node_after_the_safe_stop_naming_it(node_env, signum):
    process = _start("run", node_env, serving=True)
    process.send_signal(signum)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 0, stderr
    assert stdout.splitlines()[-1] == f"safe_stop: {signal.Signals(signum).name}"


def test_a_node_whose_parent_is_gone_stops_after_the_safe_stop(node_env):
    # the parent it is told of is not its parent: as if that process had died
    process = _start("run", dict(node_env, **{PARENT_PID_ENV: str(os.getpid() + 1_000_000)}))
    stdout, stderr = process.communicate(timeout=60)  # a node that never stopped fails here
    assert process.returncode == 0, stderr
    assert stdout.splitlines()[-1].startswith("safe_stop: the parent process ")
    assert stdout.splitlines()[-1].endswith(" is gone")
