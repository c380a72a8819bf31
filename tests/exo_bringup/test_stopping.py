"""End to end through real processes: how a run stops, whatever stops it, and what the
leg gets meanwhile (safe torque off, seen from the bag and from outside)."""
import os
import signal
import time

import pytest

from exo_bringup.orchestrator import RunRequest, run_graph
from exo_sim.scenario import load_scenario
from tests.exo_bringup.graphutil import (
    bag_joint_states,
    children_of,
    kill_controller,
    start_exo_run,
)

pytestmark = pytest.mark.ros


def test_a_graph_that_never_connects_ends_with_the_missing_endpoint_and_no_process_left(
        tmp_path, monkeypatch):
    from exo_bringup import orchestrator

    hung = tuple((name, "tests.exo_bringup.idle_node" if name == "exo_metrics" else module)
                 for name, module in orchestrator.NODE_MODULES)
    monkeypatch.setattr(orchestrator, "NODE_MODULES", hung)
    monkeypatch.setattr(orchestrator, "CONNECT_TIMEOUT", 5.0)
    with pytest.raises(orchestrator.GraphError,
                       match="graph never connected within 5 s: exo_metrics does not"):
        run_graph(RunRequest(load_scenario("paper_nominal"), "pd_adrc", out=tmp_path))
    assert children_of(tmp_path) == []


def test_a_killed_node_ends_the_run_with_a_one_line_reason_and_no_process_left(tmp_path):
    process = start_exo_run(tmp_path, "--bag", str(tmp_path / "bag"))
    kill_controller(process, tmp_path)
    stamps = [stamp for stamp, _ in bag_joint_states(tmp_path / "bag")]  # readable up to the fault
    assert len(stamps) > 100 and stamps == sorted(stamps)


def test_in_realtime_a_killed_controller_gives_zero_torque_before_the_run_stops(tmp_path):
    process = start_exo_run(tmp_path, "--mode", "realtime", "--bag", str(tmp_path / "bag"))
    kill_controller(process, tmp_path)
    states = bag_joint_states(tmp_path / "bag")
    stamps = [stamp for stamp, _ in states]
    assert len(stamps) > 100 and stamps == sorted(stamps)
    assert any(effort != (0.0, 0.0) for _, effort in states), "no torque was ever applied"
    last_command = bag_joint_states(tmp_path / "bag", "/joint_command")[-1][0]
    # zero torque from the tick after command_timeout (20 ms) without a command; a sample
    # carries the torque applied up to it, and its tick may run up to a period late
    cut_off = last_command + (20 + 3) * 10**6
    after = [effort for stamp, effort in states if stamp > cut_off]
    assert len(after) > 100, "too little recorded after the controller died"  # aftermath
    assert all(effort == (0.0, 0.0) for effort in after)
    plant_log = (tmp_path / "out" / "logs" / "exo_plant.log").read_text()
    assert "safe torque off" in plant_log


@pytest.mark.parametrize("recorded", [False, True], ids=["no_bag", "bag"])
def test_in_realtime_a_killed_controller_gives_a_bystander_zero_torque_within_the_timeout(
        tmp_path, recorded):
    """From outside the run: the plant's zero-torque sample reaches another process within
    command_timeout (20 ms) + 2 ticks of sample time after the last command (the watchdog's
    cut, or the plant's safe stop, whichever comes first), with its reason."""
    from exo_bringup.domain import lease_domain
    from tests.rosutil import Bystander

    lease = lease_domain({})
    lease.release()  # exo run takes it from the environment and holds it
    bystander = Bystander(lease.domain_id)
    try:
        bag = ("--bag", str(tmp_path / "bag")) if recorded else ()
        process = start_exo_run(tmp_path, "--mode", "realtime", *bag,
                                 env=dict(os.environ, ROS_DOMAIN_ID=str(lease.domain_id)))
        assert bystander.commands and len(bystander.states) > 100, "the bystander saw no run"
        kill_controller(process, tmp_path)
    finally:
        bystander.close()
    last_command = max(stamp for stamp, _ in bystander.commands)
    states = bystander.states
    assert any(effort != (0.0, 0.0) for stamp, effort in states if stamp <= last_command)
    zero = [stamp for stamp, effort in states if stamp > last_command and effort == (0.0, 0.0)]
    assert zero, "no zero-torque sample reached the bystander"
    assert zero[0] <= last_command + (20 + 2) * 10**6
    reasons = [s.message for s in bystander.statuses if s.name == "exo_plant: torque"]
    assert len(reasons) == 1 and reasons[0].startswith("safe torque off: "), reasons


def test_sigterm_stops_the_run_and_every_node(tmp_path):
    process = start_exo_run(tmp_path)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 128 + signal.SIGTERM
    assert "interrupted (SIGTERM)" in stderr and "Traceback" not in stderr
    assert children_of(tmp_path / "out") == []


def test_ctrl_c_stops_the_run_and_its_bag_stays_readable(tmp_path):
    process = start_exo_run(tmp_path, "--bag", str(tmp_path / "bag"))
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 128 + signal.SIGINT
    assert "interrupted (SIGINT)" in stderr and "Traceback" not in stderr
    assert children_of(tmp_path / "out") == []
    states = bag_joint_states(tmp_path / "bag")
    stamps = sorted({stamp for stamp, _ in states})  # a lockstep plant resends while it waits
    assert len(stamps) > 100 and stamps == list(range(0, len(stamps) * 10**6, 10**6))
    assert [stamp for stamp, _ in states] == sorted(stamp for stamp, _ in states)
    assert states[-1][1] == (0.0, 0.0)  # the plant's safe torque off, stopped last


def test_a_killed_exo_run_leaves_no_node_behind(tmp_path):
    process = start_exo_run(tmp_path)
    process.kill()
    process.communicate(timeout=10)
    deadline = time.monotonic() + 10  # each node polls its parent every 0.25 s
    while children_of(tmp_path / "out") and time.monotonic() < deadline:
        time.sleep(0.1)
    left = children_of(tmp_path / "out")
    for pid in left:  # not to leave them running if the test fails
        os.kill(pid, signal.SIGKILL)
    assert left == []
